"""`lerobot-meat-experiment` (`python -m lerobot_meat.experiments`), and the harness with the real CLIs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_meat.experiments.cli import main

PLANS = Path(__file__).resolve().parents[2] / "examples" / "plans"


def test_validate_prints_the_runs_and_resolved_flags(capsys):
    assert main(["validate", f"--plan={PLANS / 'cpu_transfer_cube.yaml'}"]) == 0
    out = capsys.readouterr().out
    assert "plan cpu_transfer_cube: 12 runs (1 tasks x 4 models x 3 seeds)" in out
    assert "  dense_act: --policy.type=act dim_model=128" in out and "dim_feedforward=1536" in out


def test_an_invalid_plan_exits_2_naming_the_field(tmp_path, plan_dict, capsys):
    plan_dict["eval"]["n_episodes"] = 0
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    assert main(["run", f"--plan={path}"]) == 2
    assert capsys.readouterr().err == (
        f"lerobot-meat-experiment run: error: invalid plan {path}: "
        "plan field 'eval.n_episodes' must be >= 1, got 0\n"
    )
    assert main(["validate", f"--plan={tmp_path / 'missing.yaml'}"]) == 2
    assert capsys.readouterr().err.startswith(
        f"lerobot-meat-experiment validate: error: invalid plan {tmp_path}"
    )


def test_dry_run_prints_the_selected_commands_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", f"--plan={PLANS / 'cpu_both_tasks.yaml'}", f"--output_dir={out}", "--dry_run=true"]
    assert main([*argv, "--only=[insertion/meat/seed_1]"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("lerobot-train ") == 1 and "# insertion/meat/seed_1 routing" in printed
    assert "# dataset insertion" in printed and "# dataset transfer_cube" not in printed
    assert f"--output_dir={out}/runs/insertion/meat/seed_1/train" in printed
    assert not out.exists()


def test_a_glob_yaml_cannot_read_is_one_line_saying_how_to_quote_it(capsys):
    plan = f"--plan={PLANS / 'cpu_both_tasks.yaml'}"
    assert main(["run", plan, "--dry_run=true", "--only=[*/meat/*]"]) == 2  # `*` starts a YAML alias
    err = capsys.readouterr().err
    assert err.startswith("lerobot-meat-experiment run: error: the value '[*/meat/*]' is not valid YAML")
    assert err.count("\n") == 1 and "quote an item that starts with *" in err
    assert main(["run", plan, "--dry_run=true", "--only=['*/meat/seed_1']"]) == 0
    printed = capsys.readouterr().out
    assert "# transfer_cube/meat/seed_1 train" in printed and "# insertion/meat/seed_1 train" in printed
    assert "/act/" not in printed


def test_aggregate_writes_the_results_of_what_exists(tmp_path, plan_dict, write_run, capsys):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    write_run(tmp_path / "out", "transfer_cube", "act", 0, [4.0, 2.0])
    assert main(["aggregate", f"--plan={path}", f"--output_dir={tmp_path / 'out'}"]) == 0
    printed = capsys.readouterr().out
    assert "| act | 100.0 | 100.0 | 50.0 | 1 | 2 |" in printed and "## Not run yet (1)" in printed
    assert json.loads((tmp_path / "out" / "results.json").read_text())["pending"] == [
        "transfer_cube/meat/seed_0"
    ]


def test_run_exits_1_naming_each_failed_run_and_its_real_error(
    tmp_path, plan_dict, fake_clis, quiet, monkeypatch, capsys
):
    from lerobot_meat.experiments import cli

    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    usage = "usage: lerobot-train [-h] [--policy.type {act,meat}] " + "[--flag FLAG] " * 40
    error = "lerobot-train: error: unrecognized arguments: --policy.load_balancin=aux_free"
    fake = fake_clis(fail={"--policy.type=meat": f"{usage}\n{error}\n"})
    monkeypatch.setattr(cli, "make_executor", lambda plan, args: quiet(fake))
    argv = ["run", f"--plan={path}", f"--output_dir={tmp_path / 'out'}", "--progress=false"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    last = captured.err.strip().splitlines()[-1]
    assert last == (
        "lerobot-meat-experiment run: 1 of 2 runs failed: transfer_cube/meat/seed_0 "
        f"(train exited with code 1: {error})"
    )
    assert f"| transfer_cube/meat/seed_0 | train | train exited with code 1: {error} |" in captured.out
    # a failed run skipped by --skip_failed is still a failure of the plan; once it succeeds, 0
    assert main([*argv, "--skip_failed=true"]) == 1
    monkeypatch.setattr(cli, "make_executor", lambda plan, args: quiet(fake_clis()))
    assert main(argv) == 0


def test_python_dash_m_runs_the_cli():
    result = subprocess.run(
        [sys.executable, "-m", "lerobot_meat.experiments", "validate", f"--plan={PLANS / 'gpu_paper.yaml'}"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "plan gpu_paper: 24 runs" in result.stdout


@pytest.mark.slow
def test_tiny_plan_end_to_end_with_the_real_clis(tmp_path, plan_dict, capsys):
    models = {
        "act": {"type": "act"},
        "meat": {"type": "meat"},
        # A value the config accepts (validate passes it) and torch's optimizer refuses: lerobot-train fails.
        "broken": {"type": "act", "flags": {"optimizer_lr": -1.0}},
    }
    plan_dict["models"] = models
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan_dict))
    out = tmp_path / "out"
    assert (
        main(["run", f"--plan={plan_path}", f"--output_dir={out}", "--progress=false"]) == 1
    )  # a run failed

    runs = out / "runs" / "transfer_cube"
    statuses = {m: json.loads((runs / m / "seed_0" / "status.json").read_text()) for m in models}
    assert statuses["act"]["status"] == "done", statuses["act"]
    assert statuses["meat"]["status"] == "done", statuses["meat"]
    assert statuses["broken"]["status"] == "failed" and statuses["broken"]["failed_stage"] == "train"
    assert (runs / "meat" / "seed_0" / "routing" / "table3.json").is_file()
    assert json.loads((runs / "act" / "seed_0" / "eval_info.json").read_text())["per_task"]
    results = json.loads((out / "results.json").read_text())
    assert set(results["tasks"]["transfer_cube"]["table1"]) == {"act", "meat"}
    assert "meat" in results["tasks"]["transfer_cube"]["table3"]
    assert [d["model"] for d in results["tasks"]["transfer_cube"]["differences"]] == ["meat"]
    assert [f["run"] for f in results["failed"]] == ["transfer_cube/broken/seed_0"]
    assert "Table 1" in (out / "results.md").read_text()

    # A second invocation: finished runs keep their status and logs untouched; the failed one is not retried.
    logs = {m: (runs / m / "seed_0" / "train.stdout.log").stat().st_mtime_ns for m in ("act", "meat")}
    capsys.readouterr()
    argv = ["run", f"--plan={plan_path}", f"--output_dir={out}", "--progress=false", "--skip_failed=true"]
    assert main(argv) == 1  # the failed run is still failed
    assert "3 runs: 2 done (3 skipped" in capsys.readouterr().out
    for model in ("act", "meat"):
        assert json.loads((runs / model / "seed_0" / "status.json").read_text()) == statuses[model]
        assert (runs / model / "seed_0" / "train.stdout.log").stat().st_mtime_ns == logs[model]


@pytest.mark.host_line
@pytest.mark.slow
def test_models_started_from_an_act_run_continue_it_or_upcycle_it_with_the_real_clis(tmp_path, plan_dict):
    plan_dict["models"] = {
        "act": {"type": "act"},
        "act_continued": {"type": "act", "start_from": "act"},
        "meat_upcycled": {
            "type": "meat",
            "start_from": "act",
            "flags": {"n_shared_experts": 0, "moe_layers": ["decoder"]},  # a list, as YAML gives it
        },
    }
    plan_dict["routing"]["enabled"] = False
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan_dict))
    out = tmp_path / "out"
    assert main(["run", f"--plan={plan_path}", f"--output_dir={out}", "--progress=false"]) == 0

    runs = out / "runs" / "transfer_cube"
    for model in plan_dict["models"]:
        status = json.loads((runs / model / "seed_0" / "status.json").read_text())
        assert status["status"] == "done", status
    status = json.loads((runs / "meat_upcycled" / "seed_0" / "status.json").read_text())
    assert list(status["durations_s"]) == ["upcycle", "train", "eval"]
    act = runs / "act" / "seed_0" / "train" / "checkpoints" / "000002" / "pretrained_model"  # its last step
    commands = json.loads((runs / "act_continued" / "seed_0" / "commands.json").read_text())
    assert f"--policy.path={act}" in commands["train"]["argv"]
    assert not [arg for arg in commands["train"]["argv"] if arg.startswith("--policy.type")]
    upcycled = runs / "meat_upcycled" / "seed_0"
    config = json.loads((upcycled / "upcycled" / "config.json").read_text())
    assert (config["type"], config["n_shared_experts"], config["moe_layers"]) == ("meat", 0, ["decoder"])
    trained = json.loads((upcycled / "train/checkpoints/last/pretrained_model/config.json").read_text())
    assert trained["type"] == "meat" and trained["dim_model"] == plan_dict["policy_flags"]["dim_model"]
    # Both continued for train.steps more steps, from the ACT run's weights.
    for model in ("act_continued", "meat_upcycled"):
        state = json.loads((runs / model / "seed_0/train/checkpoints/last/training_state/training_step.json")
                           .read_text())  # fmt: skip
        assert state["step"] == plan_dict["train"]["steps"]


@pytest.mark.host_line
@pytest.mark.slow  # records the dataset with the real recorder
def test_a_run_whose_start_is_missing_fails_naming_it(tmp_path, plan_dict):
    plan_dict["models"] = {"act": {"type": "act"}, "meat_upcycled": {"type": "meat", "start_from": "act"}}
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan_dict))
    out = tmp_path / "out"
    argv = [
        "run",
        f"--plan={plan_path}",
        f"--output_dir={out}",
        "--progress=false",
        "--only=['*/meat_upcycled/*']",
    ]
    main(argv)
    status = json.loads((out / "runs/transfer_cube/meat_upcycled/seed_0/status.json").read_text())
    assert status["failed_stage"] == "upcycle"
    assert (
        "transfer_cube/act/seed_0/train/checkpoints/000002/pretrained_model/model.safetensors"
        in status["error"]
    )
    assert "run transfer_cube/act/seed_0 first" in status["error"]
    assert not (out / "runs/transfer_cube/meat_upcycled/seed_0/upcycle.stdout.log").exists()  # nothing ran
