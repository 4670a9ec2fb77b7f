"""`benchmarks/lite6_control_loop.py`: MEAT's share of a 20 Hz tick on the simulated Lite 6, and its flags."""

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[3] / "benchmarks" / "lite6_control_loop.py"


@pytest.fixture(scope="module")
def control_loop():
    """The script as a module (benchmarks/ is not a package)."""
    spec = importlib.util.spec_from_file_location("lite6_control_loop", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_the_flags_reach_the_loop_and_bad_ones_are_one_line(control_loop, monkeypatch, capsys):
    calls = []

    def measure(*args):
        calls.append(args)
        return control_loop.ControlLoopTiming(10, 4, 1, (48, 64), False, 1.0, 2.0, 3.0, 1.0, 0.5)

    monkeypatch.setattr(control_loop, "measure", measure)
    argv = ["--seconds=0.5", "--fps=10", "--image_height=48", "--image_width=64", "--policy.paper_dims=true"]
    argv += ["--policy.temporal_ensembling=false", "--policy.device=cpu"]
    assert control_loop.COMMAND.main(argv) == 0
    assert calls == [(0.5, 10, (48, 64), True, False, "cpu")]
    assert "ticks: 4\n" in capsys.readouterr().out

    assert control_loop.COMMAND.main(["--seconds=0.05"]) == 2  # one tick, which is left out
    assert "--seconds x --fps must be 2 ticks or more" in capsys.readouterr().err
    assert control_loop.COMMAND.main(["--image-size", "96x128"]) == 2
    assert capsys.readouterr().err.startswith("benchmarks/lite6_control_loop.py: error: ")


@pytest.mark.host_line
@pytest.mark.slow
def test_the_control_loop_timing_counts_every_tick(control_loop):
    timing = control_loop.measure(seconds=0.3, fps=20, image_size=(24, 32))
    assert timing.ticks == 5  # 6 ticks, the first left out
    assert 0.0 <= timing.share_policy_within_tick <= 1.0 and 0.0 <= timing.share_ticks_on_time <= 1.0
    assert 0 < timing.policy_ms_p50 <= timing.policy_ms_p95 <= timing.policy_ms_max
    assert timing.model_parameters > 1_000_000  # ResNet18 + the transformer
