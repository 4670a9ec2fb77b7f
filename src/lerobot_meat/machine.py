"""What a run or a measurement ran on: the host, the CPU and the vector instructions it offers, the package
versions, where the plugin's code was imported from, and the variables that steer PyTorch's and MKL's kernels.

The vector instructions matter for reproducing results, not only for speed: PyTorch and MKL pick their float
kernels by them when they start, and kernels picked differently give different bits (docs/kitchen.md: on one
machine, PyTorch's AVX2 kernels against its default ones), so the same code, seed and data can train different
checkpoints on CPUs that differ there. Nothing here imports torch: the experiment harness records this for the
commands it starts, which run with the same interpreter and environment.
"""

from __future__ import annotations

import contextlib
import os
import platform
import socket
from dataclasses import asdict, dataclass, field, fields
from importlib import metadata, util
from pathlib import Path
from typing import Any

# the /proc/cpuinfo flags that decide which float kernels PyTorch and MKL run
VECTOR_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile")
# variables that override the kernels' choice, split reductions over threads, or put other code first
ENVIRONMENT_VARIABLES = (
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
    "OMP_NUM_THREADS",
    "PYTHONPATH",
)
PACKAGES = ("torch", "lerobot", "lerobot-policy-meat", "mujoco", "numpy")
CPUINFO = Path("/proc/cpuinfo")


def _first_cpuinfo_value(key: str, cpuinfo: Path) -> str | None:
    """The first CPU's `key` line in `/proc/cpuinfo`, None where there is none or the file is unreadable."""
    with contextlib.suppress(OSError):
        for line in cpuinfo.read_text().splitlines():
            name, _, value = line.partition(":")
            if name.strip() == key:
                return value.strip()
    return None


def cpu_name(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name (`/proc/cpuinfo`), else what `platform` knows."""
    return _first_cpuinfo_value("model name", cpuinfo) or platform.processor() or platform.machine()


def cpu_vector_flags(cpuinfo: Path = CPUINFO) -> list[str]:
    """Which of `VECTOR_FLAGS` the first CPU lists, in that order; empty where `/proc/cpuinfo` is unreadable
    (not Linux)."""
    present = set((_first_cpuinfo_value("flags", cpuinfo) or "").split())
    return [flag for flag in VECTOR_FLAGS if flag in present]


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed version of each distribution, "not installed" where it is missing."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def plugin_source() -> str:
    """The folder `lerobot_meat` is imported from: a checkout or worktree put first on `PYTHONPATH` runs its
    own code, whatever version is installed."""
    spec = util.find_spec("lerobot_meat")
    return str(Path(spec.origin).parent) if spec is not None and spec.origin else ""


@dataclass
class Machine:
    """One machine and interpreter, as the commands a harness starts there run.

    Attributes:
        vector_flags: Those of `VECTOR_FLAGS` the CPU lists.
        packages: Installed version of each of `PACKAGES`.
        source: Where `lerobot_meat` is imported from (`plugin_source`).
        variables: Those of `ENVIRONMENT_VARIABLES` that are set.
    """

    host: str = ""
    cpu: str = ""
    cpu_count: int | None = None
    vector_flags: list[str] = field(default_factory=list)
    python: str = ""
    packages: dict[str, str] = field(default_factory=dict)
    source: str = ""
    variables: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Machine:
        """Lenient, as status files are read: unknown keys are dropped, missing ones keep their defaults."""
        names = {f.name for f in fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in names})


def describe_machine() -> Machine:
    """This machine and this interpreter's packages, as the commands it starts will run them."""
    return Machine(
        host=socket.gethostname(),
        cpu=cpu_name(),
        cpu_count=os.cpu_count(),
        vector_flags=cpu_vector_flags(),
        python=platform.python_version(),
        packages=package_versions(),
        source=plugin_source(),
        variables={name: os.environ[name] for name in ENVIRONMENT_VARIABLES if name in os.environ},
    )
