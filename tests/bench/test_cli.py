"""The command line: flags -> settings, targets, the JSON and Markdown files, refusals before any timing."""

import json
import runpy
import sys

import pytest
import torch

from lerobot_meat.bench.cli import DEFAULT_TARGETS, build_parser, main, settings_from_args, targets_from_args

DIFFUSION_MODULE = "lerobot.policies.diffusion.modeling_diffusion"


def test_main_writes_json_and_markdown(tmp_path, capsys):
    output = tmp_path / "out" / "bench.json"
    assert main(["--quick", "--no-progress", "--output", str(output)]) == 0
    results = json.loads(output.read_text())
    assert set(results["models"]) == {"meat", "act", "dense_act", "diffusion"}
    assert results["settings"]["quick"] and not results["settings"]["profile"]
    assert "profile" not in results and "profile" not in results["layer"]
    assert "layer" in results and len(results["targets"]) == 8 + 3
    assert {target["threshold"] for target in results["targets"]} == {"<= 1.1", ">= 16.0"}
    markdown = output.with_suffix(".md").read_text()
    assert "| Dense ACT (FLOP-matched) |" in markdown and "MoE / dense" in markdown
    assert "| MEAT |" in capsys.readouterr().out


def test_layer_only_with_its_flags_and_a_target_from_the_command_line(tmp_path):
    output = tmp_path / "layer.json"
    argv = ["--quick", "--layer", "--layer-batches", "1", "3", "--layer-repetitions", "3", "--no-progress"]
    argv += ["--layer-target", "1e6", "--markdown", str(tmp_path / "layer.md"), "--output", str(output)]
    assert main(argv) == 0
    results = json.loads(output.read_text())
    assert "models" not in results and "ratios" not in results and "profile" not in results["layer"]
    assert sorted({case["batch"] for case in results["layer"]["cases"]}) == [1, 3]
    assert all(case["moe_ms"]["n"] == 3 for case in results["layer"]["cases"])
    assert {target["threshold"] for target in results["targets"]} == {"<= 1000000.0"}
    assert all(target["met"] for target in results["targets"])
    assert "<= 1000000.0" in (tmp_path / "layer.md").read_text()


def test_flags_reach_the_settings_and_the_targets():
    parse = build_parser().parse_args
    settings = settings_from_args(
        parse(
            ["--quick", "--models", "meat", "act", "--image-size", "48", "64", "--threads", "2", "--no-layer"]
        )
    )
    assert settings.quick and settings.models == ("meat", "act") and settings.image_size == (48, 64)
    assert settings.threads == 2 and settings.run_policies and not settings.run_layer
    assert settings_from_args(parse(["--profile", "--layer"])).profile
    assert not settings_from_args(parse(["--layer"])).run_policies
    assert settings_from_args(parse(["--quick"])).lerobot_cuda_flags is True
    assert settings_from_args(parse(["--quick", "--no-lerobot-cuda-flags"])).lerobot_cuda_flags is False
    assert not settings_from_args(parse([])).quick
    assert targets_from_args(parse([])) == DEFAULT_TARGETS
    custom = targets_from_args(parse(["--policy-target", "1.2", "--diffusion-target", "8"]))
    assert (custom.layer_max, custom.policy_max, custom.diffusion_min) == (
        DEFAULT_TARGETS.layer_max,
        1.2,
        8.0,
    )


def test_cuda_without_a_gpu_is_refused_at_the_command_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    output = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exit_info:
        main(["--quick", "--device", "cuda", "--output", str(output)])
    assert exit_info.value.code == 2
    assert "device 'cuda': CUDA is not available" in capsys.readouterr().err
    assert not output.exists()


def test_diffusion_without_its_extra_is_refused_before_any_timing(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, DIFFUSION_MODULE, None)
    output = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exit_info:
        main(["--quick", "--no-progress", "--output", str(output)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--models meat act dense_act" in err and 'pip install "lerobot[diffusion]"' in err
    assert not output.exists()


def test_one_file_for_json_and_markdown_is_refused_and_ctrl_c_is_one_line(monkeypatch, tmp_path, capsys):
    from lerobot_meat.bench import cli

    same = tmp_path / "bench.out"
    with pytest.raises(SystemExit) as exit_info:
        main(["--quick", "--no-progress", "--output", str(same), "--markdown", str(same)])
    assert exit_info.value.code == 2 and "name one file" in capsys.readouterr().err

    def interrupted(settings):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run_benchmark", interrupted)
    output = tmp_path / "bench.json"
    assert main(["--quick", "--no-progress", "--output", str(output)]) == 130
    assert capsys.readouterr().err.strip() == "lerobot-meat-bench: interrupted; nothing was written"
    assert not output.exists()


def test_python_dash_m_runs_the_command_line(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["python -m lerobot_meat.bench", "--help"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("lerobot_meat.bench", run_name="__main__")
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: lerobot-meat-bench") and "--layer-target" in out
