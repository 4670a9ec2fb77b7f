"""What a run or a measurement ran on: the host, the CPU and the vector instructions it offers, the package
versions and the variables that steer PyTorch's and MKL's kernel choice.

The vector instructions matter for reproducing results, not only for speed: PyTorch and MKL pick AVX-512 or
AVX2 kernels when they start, and the two sum in different orders, so the same code, seed and data train to
different checkpoints on CPUs that differ there (docs/kitchen.md). Nothing here imports torch: the
experiment harness records this for the commands it starts, which use the same interpreter.
"""

from __future__ import annotations

import contextlib
import os
import platform
import socket
from dataclasses import asdict, dataclass, field, fields
from importlib import metadata
from pathlib import Path
from typing import Any

# the /proc/cpuinfo flags that decide which float kernels PyTorch and MKL run
VECTOR_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile")
# environment variables that override that choice, or the threads a reduction is split over
KERNEL_VARIABLES = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "MKL_CBWR", "OMP_NUM_THREADS")
PACKAGES = ("torch", "lerobot", "lerobot-policy-meat", "mujoco", "numpy")
CPUINFO = Path("/proc/cpuinfo")


def cpu_name(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name (`/proc/cpuinfo`), else what `platform` knows."""
    with contextlib.suppress(OSError):
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def cpu_vector_flags(cpuinfo: Path = CPUINFO) -> list[str]:
    """Which of `VECTOR_FLAGS` the first CPU lists, in that order; empty where `/proc/cpuinfo` is unreadable
    (not Linux)."""
    with contextlib.suppress(OSError):
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("flags"):
                present = set(line.split(":", 1)[1].split())
                return [flag for flag in VECTOR_FLAGS if flag in present]
    return []


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed version of each distribution, "not installed" where it is missing."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


@dataclass(frozen=True)
class Machine:
    host: str
    cpu: str
    cpu_count: int | None
    vector_flags: list[str]  # of VECTOR_FLAGS
    python: str
    packages: dict[str, str] = field(default_factory=dict)
    kernel_variables: dict[str, str] = field(default_factory=dict)  # those of KERNEL_VARIABLES that are set

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Machine:
        """Lenient, as status files are read: unknown keys are dropped, missing ones left empty."""
        defaults = {"host": "", "cpu": "", "cpu_count": None, "vector_flags": [], "python": ""}
        names = {f.name for f in fields(cls)}
        return cls(**{**defaults, **{key: value for key, value in data.items() if key in names}})


def describe_machine() -> Machine:
    """This machine and this interpreter's packages, as the commands it starts will run them."""
    return Machine(
        host=socket.gethostname(),
        cpu=cpu_name(),
        cpu_count=os.cpu_count(),
        vector_flags=cpu_vector_flags(),
        python=platform.python_version(),
        packages=package_versions(),
        kernel_variables={name: os.environ[name] for name in KERNEL_VARIABLES if name in os.environ},
    )
