"""What a run ran on: the CPU's vector instructions, read from /proc/cpuinfo, and the package versions."""

from pathlib import Path

import pytest

from lerobot_meat.machine import Machine, cpu_name, cpu_vector_flags, describe_machine, package_versions

# first lines of /proc/cpuinfo on two 2-core machines of the same name, one with AVX-512 and one without
AVX512 = "model name\t: AMD EPYC\nflags\t\t: fpu sse2 avx fma avx2 avx512f avx512dq avx512_bf16 avx512_vnni\n"
AVX2 = "model name\t: AMD EPYC\nflags\t\t: fpu sse2 avx fma avx2 sha_ni\n"


@pytest.mark.parametrize(
    ("cpuinfo", "expected"),
    [(AVX512, ["avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni"]), (AVX2, ["avx2", "fma"])],
    ids=["avx512", "avx2"],
)
def test_the_vector_flags_tell_apart_cpus_of_one_name(tmp_path, cpuinfo, expected):
    path = tmp_path / "cpuinfo"
    path.write_text(cpuinfo + "processor\t: 1\nflags\t\t: something else\n")
    assert cpu_name(path) == "AMD EPYC"
    assert cpu_vector_flags(path) == expected


def test_without_cpuinfo_there_are_no_flags_and_still_a_name(tmp_path):
    assert cpu_vector_flags(tmp_path / "missing") == []
    assert cpu_name(tmp_path / "missing")


def test_this_machine_is_described_with_its_variables_and_the_code_it_imports(monkeypatch):
    import lerobot_meat

    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx2")
    monkeypatch.delenv("MKL_CBWR", raising=False)
    machine = describe_machine()
    assert machine.variables["ATEN_CPU_CAPABILITY"] == "avx2"
    assert "MKL_CBWR" not in machine.variables
    assert machine.source == str(Path(lerobot_meat.__file__).parent)
    assert machine.packages["lerobot-policy-meat"] != "not installed"
    assert package_versions(("surely-not-a-distribution",)) == {"surely-not-a-distribution": "not installed"}
    assert Machine.from_dict({**machine.to_dict(), "added_later": 1}) == machine
    assert Machine.from_dict({}) == Machine()
