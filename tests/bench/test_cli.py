"""The command line: flags -> settings, targets, the JSON and Markdown files, refusals before any timing."""

import json
import runpy
import sys

import pytest
import torch

from lerobot_meat.bench.cli import COMMAND, DEFAULT_TARGETS, main

DIFFUSION_MODULE = "lerobot.policies.diffusion.modeling_diffusion"


def test_main_writes_json_and_markdown(tmp_path, capsys):
    output = tmp_path / "out"
    assert main(["--quick=true", "--progress=false", f"--output_dir={output}"]) == 0
    results = json.loads((output / "benchmark.json").read_text())
    assert set(results["models"]) == {"meat", "act", "dense_act", "diffusion"}
    assert results["settings"]["quick"] and not results["settings"]["profile"]
    assert "profile" not in results and "profile" not in results["layer"]
    assert "layer" in results and len(results["targets"]) == 8 + 3
    assert {target["threshold"] for target in results["targets"]} == {"<= 1.1", ">= 16.0"}
    markdown = (output / "benchmark.md").read_text()
    assert "| Dense ACT (FLOP-matched) |" in markdown and "MoE / dense" in markdown
    assert "| MEAT |" in capsys.readouterr().out
    assert sorted(path.name for path in output.iterdir()) == ["benchmark.json", "benchmark.md"]


def test_layer_only_with_its_flags_and_a_target_from_the_command_line(tmp_path):
    argv = ["--quick=true", "--policies=false", "--layer_batches=[1,3]", "--layer_repetitions=3"]
    argv += ["--progress=false", "--layer_target=1e6", f"--output_dir={tmp_path}"]
    assert main(argv) == 0
    results = json.loads((tmp_path / "benchmark.json").read_text())
    assert "models" not in results and "ratios" not in results and "profile" not in results["layer"]
    assert sorted({case["batch"] for case in results["layer"]["cases"]}) == [1, 3]
    assert all(case["moe_ms"]["n"] == 3 for case in results["layer"]["cases"])
    assert {target["threshold"] for target in results["targets"]} == {"<= 1000000.0"}
    assert all(target["met"] for target in results["targets"])
    assert "<= 1000000.0" in (tmp_path / "benchmark.md").read_text()


def test_flags_reach_the_settings_and_the_targets():
    parse = COMMAND.parse
    config = parse(
        ["--quick=true", "--models=[meat,act]", "--image_height=48", "--image_width=64", "--threads=2",
         "--layer=false", "--cameras=[top,front]"]
    )  # fmt: skip
    settings = config.settings()
    assert settings.quick and settings.models == ("meat", "act") and settings.image_size == (48, 64)
    assert settings.threads == 2 and settings.run_policies and not settings.run_layer
    assert settings.cameras == ("top", "front")
    assert parse(["--image_width=64"]).settings().image_size == (480, 64)  # the other side keeps its default
    assert parse(["--quick=true", "--image_height=16"]).settings().image_size == (16, 32)
    assert parse(["--profile=true", "--policies=false"]).settings().profile
    assert not parse(["--policies=false"]).settings().run_policies
    assert parse(["--quick=true"]).settings().lerobot_cuda_flags is True
    assert parse(["--quick=true", "--lerobot_cuda_flags=false"]).settings().lerobot_cuda_flags is False
    assert not parse([]).settings().quick
    assert parse([]).targets() == DEFAULT_TARGETS
    custom = parse(["--policy_target=1.2", "--diffusion_target=8"]).targets()
    assert (custom.layer_max, custom.policy_max, custom.diffusion_min) == (
        DEFAULT_TARGETS.layer_max,
        1.2,
        8.0,
    )


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--models=[meat,gpt]"], "--models must be a non-empty subset of"),
        (["--optimizer=sgd"], "--optimizer must be fused, foreach or for-loop, got 'sgd'"),
        (["--repetitions=0"], "--repetitions, --layer_repetitions and --batch_size must be >= 1"),
        (["--policies=false", "--layer=false"], "leave nothing to benchmark"),
        (["--image-size", "48", "64"], "unrecognized arguments"),
        (["--output=bench.json"], "unrecognized arguments"),
    ],
    ids=["model", "optimizer", "repetitions", "nothing", "old-image-size", "old-output"],
)
def test_a_bad_flag_is_one_line_naming_it_before_any_timing(monkeypatch, capsys, flags, message):
    from lerobot_meat.bench import cli

    monkeypatch.setattr(cli, "run_benchmark", lambda settings: pytest.fail("timed despite a bad flag"))
    assert main(["--quick=true", *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lerobot-meat-bench: error: ") and message in err and err.count("\n") == 1


def test_cuda_without_a_gpu_is_refused_at_the_command_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["--quick=true", "--device=cuda", f"--output_dir={tmp_path / 'out'}"]) == 2
    assert "--device=cuda: CUDA is not available" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_diffusion_without_its_extra_is_refused_before_any_timing(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, DIFFUSION_MODULE, None)
    assert main(["--quick=true", "--progress=false", f"--output_dir={tmp_path / 'out'}"]) == 2
    err = capsys.readouterr().err
    assert "--models='[meat,act,dense_act]'" in err and 'pip install "lerobot[diffusion]"' in err
    assert not (tmp_path / "out").exists()


def test_an_output_dir_that_is_a_file_is_refused_and_ctrl_c_is_one_line(monkeypatch, tmp_path, capsys):
    from lerobot_meat.bench import cli

    file = tmp_path / "bench.json"
    file.write_text("{}")
    assert main(["--quick=true", "--progress=false", "--models=[act]", f"--output_dir={file}"]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err and file.read_text() == "{}"

    def interrupted(settings):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run_benchmark", interrupted)
    output = tmp_path / "out"
    assert main(["--quick=true", "--progress=false", f"--output_dir={output}"]) == 130
    assert capsys.readouterr().err.strip() == "lerobot-meat-bench: interrupted; nothing was written"
    assert not output.exists()


def test_python_dash_m_runs_the_command_line(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["python -m lerobot_meat.bench", "--help"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("lerobot_meat.bench", run_name="__main__")
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: lerobot-meat-bench") and "--layer_target" in out and "--image_height" in out
