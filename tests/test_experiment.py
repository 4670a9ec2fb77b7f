"""The experiment harness: plan validation, bookkeeping (fake executor), aggregation, and the real CLIs."""

import copy
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from helpers import TINY_DIMS
from lerobot_meat import MEATConfig, experiment
from lerobot_meat.experiment import PlanError

PLANS = Path(__file__).resolve().parents[1] / "examples" / "plans"


def minimal_plan(**overrides) -> dict:
    plan = {
        "name": "tiny",
        "tasks": ["transfer_cube"],
        "seeds": [0],
        "observation": {"cameras": [], "environment_state": True},
        "dataset": {"num_episodes": 2, "episode_length": 60, "shadows": False},
        "train": {"steps": 2, "batch_size": 2, "log_freq": 1},
        "eval": {"n_episodes": 1, "batch_size": 1, "seed": 1000, "episode_length": 10},
        "routing": {"episodes": 1, "max_steps": 20},
        "policy_flags": dict(TINY_DIMS),
        "models": {"act": {"type": "act"}, "meat": {"type": "meat"}},
    }
    plan.update(overrides)
    return plan


def eval_info(max_rewards: list[float]) -> dict:
    """The part of lerobot-eval's eval_info.json the harness reads."""
    return {"per_task": [{"task_group": "aloha", "metrics": {"max_rewards": max_rewards}}], "overall": {}}


# --- plans ----------------------------------------------------------------------------------------------
def test_meat_defaults_match_meatconfig():
    defaults = {f.name: f.default for f in dataclasses.fields(MEATConfig)}
    assert {key: defaults[key] for key in experiment.MEAT_DEFAULTS} == experiment.MEAT_DEFAULTS


COMMITTED_PLANS = sorted(PLANS.glob("*.yaml"))


@pytest.mark.parametrize("path", COMMITTED_PLANS, ids=lambda p: p.name)
def test_committed_plans_validate(path):
    assert experiment.plan_runs(experiment.load_plan(path))


@pytest.mark.parametrize("path", COMMITTED_PLANS, ids=lambda p: p.name)
def test_comparison_plans_hold_the_four_models(path):
    plan = experiment.load_plan(path)
    assert {"act", "meat", "meat_aux_free", "dense_act"} <= set(plan.models)
    assert plan.models["meat_aux_free"].flags["load_balancing"] == "aux_free"
    meat = plan.models["meat"].flags
    assert plan.models["dense_act"].flags["dim_feedforward"] == meat["dim_feedforward"] * 3
    assert ("meat", "dense_act") in plan.comparisons and ("meat", "act") in plan.comparisons
    assert len(plan.seeds) >= 3 and plan.eval.n_episodes == 50  # the paper's 3 seeds at least


def test_calibration_plan_differs_from_cpu_transfer_cube_only_in_steps_and_added_seeds():
    calibration = experiment.load_plan(PLANS / "cpu_calibration.yaml")
    reference = experiment.load_plan(PLANS / "cpu_transfer_cube.yaml")
    assert (calibration.models, calibration.comparisons) == (reference.models, reference.comparisons)
    assert calibration.routing == reference.routing
    assert calibration.seeds[: len(reference.seeds)] == reference.seeds  # the same seeds, and more
    assert calibration.train.steps == 2 * reference.train.steps
    assert dataclasses.replace(calibration.train, steps=reference.train.steps) == reference.train
    assert (calibration.eval, calibration.dataset, calibration.observation) == (
        reference.eval,
        reference.dataset,
        reference.observation,
    )


def test_gpu_plan_keeps_imagenet_weights_and_paper_settings():
    plan = experiment.load_plan(PLANS / "gpu_paper.yaml")
    assert plan.seeds == [0, 42, 100] and plan.observation.cameras == ["top"]
    assert (plan.observation.image_height, plan.observation.image_width) == (480, 640)
    for model in plan.models.values():
        assert "pretrained_backbone_weights" not in model.flags  # the default: ImageNet ResNet18
        assert model.flags["chunk_size"] == 100 and model.flags["n_decoder_layers"] == 7


def test_flop_match_uses_the_meat_models_flags():
    data = minimal_plan(
        models={
            "meat": {"type": "meat", "flags": {"dim_feedforward": 100, "top_k": 1, "n_shared_experts": 0}},
            "dense": {"type": "act", "flop_match": "meat"},
        }
    )
    assert experiment.parse_plan(data).models["dense"].flags["dim_feedforward"] == 100


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda p: p.pop("seeds"), "seeds"),
        (lambda p: p.update(tasks=["pick_place"]), "tasks"),
        (lambda p: p.update(seeds=[0, 0]), "seeds"),
        (lambda p: p["train"].update(steps=0), "train.steps"),
        (lambda p: p["train"].update(step=5), "train"),
        (lambda p: p["eval"].update(n_episodes="50"), "eval.n_episodes"),
        (lambda p: p["eval"].pop("seed"), "eval"),
        (lambda p: p["models"]["act"].update(type=""), "models.act.type"),
        (lambda p: p["models"].update(dense={"type": "act", "flop_match": "act"}), "models.dense.flop_match"),
        (lambda p: p["models"]["act"].update(flags={"device": "cuda"}), "models.act.flags"),
        (lambda p: p.update(baseline="dp"), "baseline"),
        (lambda p: p.update(comparisons=[["meat", "meat"]]), "comparisons[0]"),
        (lambda p: p["observation"].update(environment_state=False), "observation"),
        (lambda p: p["observation"].update(cameras=["side"]), "observation.cameras"),
        (lambda p: p["eval"].update(env_flags={"cameras": ["top"]}), "eval.env_flags"),
    ],
)
def test_plan_validation_names_the_field(change, field):
    data = minimal_plan()
    change(data)
    with pytest.raises(PlanError, match=re.escape(f"'{field}'")):
        experiment.parse_plan(data)


def test_load_plan_reads_yaml_and_json(tmp_path):
    import yaml

    (tmp_path / "p.yaml").write_text(yaml.safe_dump(minimal_plan()))
    (tmp_path / "p.json").write_text(json.dumps(minimal_plan()))
    assert (
        experiment.load_plan(tmp_path / "p.yaml").models == experiment.load_plan(tmp_path / "p.json").models
    )
    (tmp_path / "bad.yaml").write_text("name: [unclosed")
    with pytest.raises(PlanError, match="not valid YAML"):
        experiment.load_plan(tmp_path / "bad.yaml")


def test_commands_use_the_same_eval_seed_and_the_run_seed():
    plan = experiment.parse_plan(minimal_plan(seeds=[3, 4]))
    out = Path("/x")
    for run in experiment.plan_runs(plan):
        train = experiment.train_command(plan, out, run)
        evaluation = experiment.eval_command(plan, out, run)
        assert f"--seed={run.seed}" in train and "--seed=1000" in evaluation
        assert "--env.cameras=[]" in evaluation and "--env.environment_state=true" in evaluation
        assert "--policy.pretrained_backbone_weights=null" in train
        assert ("routing" in experiment.run_commands(plan, out, run)) == (run.model == "meat")


# --- bookkeeping with a fake executor ------------------------------------------------------------------
class FakeCLIs:
    """Writes what each real CLI would, from its argv; `fail` maps a substring of argv to a failure."""

    def __init__(self, fail: dict[str, str] | None = None):
        self.fail = fail or {}
        self.calls: list[list[str]] = []

    def __call__(self, cmd, stdout: Path, stderr: Path, timeout) -> int:
        self.calls.append(cmd)
        stdout.write_text("")
        line = " ".join(cmd)
        for needle, message in self.fail.items():
            if needle in line:
                stderr.write_text(message)
                return 1
        stderr.write_text("")
        args = dict(arg.lstrip("-").split("=", 1) for arg in cmd[1:] if "=" in arg)
        name = Path(cmd[0]).name
        if name == "lerobot-meat-scripted":
            root = Path(args["root"])
            root.mkdir(parents=True)
            summary = {
                "task": args["task"],
                "n_episodes": 2,
                "n_success": 2,
                "n_saved": 2,
                "success_rate": 1.0,
            }
            (root / "scripted_summary.json").write_text(json.dumps(summary))
        elif name == "lerobot-train":
            checkpoint = Path(args["output_dir"]) / "checkpoints" / "last" / "pretrained_model"
            checkpoint.mkdir(parents=True)
            (checkpoint / "config.json").write_text("{}")
        elif name == "lerobot-eval":
            Path(args["output_dir"]).mkdir(parents=True)
            (Path(args["output_dir"]) / "eval_info.json").write_text(json.dumps(eval_info([4, 2, 0])))
        elif name == "lerobot-meat-routing":
            Path(args["output-dir"]).mkdir(parents=True)
            row = {
                "variant": "MEAT",
                "normalized_entropy": 0.9,
                "effective_experts": 3.5,
                "kl_to_uniform": 0.1,
            }
            (Path(args["output-dir"]) / "table3.json").write_text(json.dumps([row]))
        return 0


def test_failed_recording_and_failed_run_do_not_stop_the_plan(tmp_path):
    plan = experiment.parse_plan(
        minimal_plan(
            tasks=["transfer_cube", "insertion"],
            models={**minimal_plan()["models"], "broken": {"type": "act"}},
        )
    )
    fake = FakeCLIs(
        fail={"--task=insertion": "RuntimeError: no episode was saved", "broken/seed_0/train": "bad flag"}
    )
    statuses = experiment.execute_plan(plan, tmp_path, executor=fake, progress=False, log=lambda _: None)
    assert {k: v["status"] for k, v in statuses.items()} == {
        "transfer_cube/act/seed_0": "done",
        "transfer_cube/meat/seed_0": "done",
        "transfer_cube/broken/seed_0": "failed",
        "insertion/act/seed_0": "failed",
        "insertion/meat/seed_0": "failed",
        "insertion/broken/seed_0": "failed",
    }
    assert "no episode was saved" in statuses["insertion/meat/seed_0"]["error"]
    assert statuses["transfer_cube/broken/seed_0"]["failed_stage"] == "train"
    # The recorder is tried once per sitting, not once per run.
    assert sum(Path(c[0]).name == "lerobot-meat-scripted" for c in fake.calls) == 2
    run = tmp_path / "runs" / "transfer_cube" / "meat" / "seed_0"
    assert {"train", "eval", "routing"} == set(json.loads((run / "commands.json").read_text()))
    assert (run / "eval_info.json").is_file() and (run / "train.stderr.log").is_file()

    results = experiment.aggregate_plan(plan, tmp_path, n_boot=200)
    assert set(results["tasks"]["transfer_cube"]["table1"]) == {"act", "meat"}
    assert results["tasks"]["insertion"]["table1"] == {}
    assert len(results["failed"]) == 4
    assert results["tasks"]["transfer_cube"]["table3"]["meat"]["figures"]["effective_experts"]["mean"] == 3.5
    text = (tmp_path / "results.md").read_text()
    assert "Failed runs" in text and "transfer_cube/broken/seed_0" in text

    # A second sitting: finished runs are not touched, only failed ones are retried (unless told not to).
    fake2 = FakeCLIs()
    again = experiment.execute_plan(plan, tmp_path, executor=fake2, progress=False, log=lambda _: None)
    assert again["transfer_cube/act/seed_0"]["skipped"]
    assert not any("transfer_cube/act/" in " ".join(c) for c in fake2.calls)
    assert all(s["status"] == "done" for s in again.values())
    fake3 = FakeCLIs()
    experiment.execute_plan(plan, tmp_path, executor=fake3, progress=False, log=lambda _: None)
    assert fake3.calls == []


def test_a_failed_run_resumes_at_its_failed_stage(tmp_path):
    plan = experiment.parse_plan(minimal_plan())
    experiment.execute_plan(plan, tmp_path, executor=FakeCLIs(fail={"lerobot-eval": "boom"}), progress=False)
    fake = FakeCLIs()
    statuses = experiment.execute_plan(plan, tmp_path, executor=fake, progress=False)
    assert statuses["transfer_cube/meat/seed_0"]["skipped_stages"] == ["train"]
    assert [Path(c[0]).name for c in fake.calls] == ["lerobot-eval", "lerobot-eval", "lerobot-meat-routing"]


def test_dry_run_writes_nothing(tmp_path):
    lines = []
    experiment.execute_plan(
        experiment.parse_plan(minimal_plan()), tmp_path / "out", dry_run=True, log=lines.append
    )
    assert not (tmp_path / "out").exists()
    assert sum("lerobot-train" in line for line in lines) == 2


# --- aggregation ----------------------------------------------------------------------------------------
def write_run(
    out: Path, task: str, model: str, seed: int, rewards: list[float] | None, error: str = ""
) -> None:
    directory = out / "runs" / task / model / f"seed_{seed}"
    directory.mkdir(parents=True)
    status = {"run": f"{task}/{model}/seed_{seed}", "status": "failed" if rewards is None else "done"}
    if rewards is None:
        status.update(failed_stage="train", error=error)
    else:
        (directory / "eval_info.json").write_text(json.dumps(eval_info(rewards)))
    (directory / "status.json").write_text(json.dumps(status))


def test_aggregation_of_hand_written_eval_results(tmp_path):
    plan = experiment.parse_plan(
        minimal_plan(
            seeds=[0, 1, 2],
            routing={"enabled": False},
            models={"act": {"type": "act"}, "meat": {"type": "meat"}, "dense": {"type": "act"}},
        )
    )

    # 50 episodes per seed. meat: Transfer (stage 4) in 30, 25, 35 = 60/50/70 %; act: 10, 15, 20 = 20/30/40 %.
    def rewards(n4: int, n2: int) -> list[float]:
        return [4.0] * n4 + [2.0] * n2 + [0.0] * (50 - n4 - n2)

    for seed, (m4, a4) in enumerate([(30, 10), (25, 15), (35, 20)]):
        write_run(tmp_path, "transfer_cube", "meat", seed, rewards(m4, 10))
        write_run(tmp_path, "transfer_cube", "act", seed, rewards(a4, 10))
    write_run(tmp_path, "transfer_cube", "dense", 0, rewards(50, 0))
    write_run(tmp_path, "transfer_cube", "dense", 1, None, error="Traceback: boom")  # seed 2: never run

    results = experiment.aggregate_plan(plan, tmp_path)
    table = results["tasks"]["transfer_cube"]["table1"]
    assert table["meat"]["columns"]["Transfer"]["mean"] == pytest.approx(60.0)
    assert table["meat"]["columns"]["Transfer"]["std"] == pytest.approx(10.0)
    assert table["meat"]["columns"]["Lift"]["mean"] == pytest.approx(80.0)  # + the 10 stage-2 episodes
    assert table["act"]["columns"]["Transfer"]["per_run"] == pytest.approx([20.0, 30.0, 40.0])
    assert table["dense"]["n_runs"] == 1 and table["dense"]["columns"]["Transfer"]["mean"] == 100.0
    assert [f["run"] for f in results["failed"]] == ["transfer_cube/dense/seed_1"]
    assert results["pending"] == ["transfer_cube/dense/seed_2"]

    diff = next(d for d in results["tasks"]["transfer_cube"]["differences"] if d["model"] == "meat")
    assert diff["reference"] == "act" and diff["difference_pp"] == pytest.approx(30.0)
    assert diff["ci_low_pp"] < 30.0 < diff["ci_high_pp"] and diff["ci_low_pp"] > 0
    # Fixed RNG: the same files give the same interval.
    again = experiment.aggregate_plan(plan, tmp_path)["tasks"]["transfer_cube"]["differences"]
    assert again == results["tasks"]["transfer_cube"]["differences"]
    text = (tmp_path / "results.md").read_text()
    assert "| meat | 80.0 ± 10.0 | 80.0 ± 10.0 | 60.0 ± 10.0 | 3 | 50 |" in text
    assert "| meat | act | +30.0 |" in text and "transfer_cube/dense/seed_1" in text


def test_bootstrap_interval_covers_the_true_difference():
    # Simulated runs with known success probabilities: the 95% interval should contain the true
    # difference in nearly all of 40 repetitions (a 95% interval may miss ~2 by chance; allow 5).
    rng = np.random.default_rng(123)
    misses = 0
    for _ in range(40):
        a = [list(4.0 * (rng.random(50) < 0.6)) for _ in range(3)]
        b = [list(4.0 * (rng.random(50) < 0.4)) for _ in range(3)]
        d = experiment.bootstrap_difference(a, b, n_boot=2000)
        misses += not (d["ci_low_pp"] <= 20.0 <= d["ci_high_pp"])
    assert misses <= 5


def test_aggregate_results_is_pure_and_skips_empty_models():
    data = {"transfer_cube": {"act": {0: [4.0, 0.0]}, "meat": {}}}
    before = copy.deepcopy(data)
    results = experiment.aggregate_results(data, {}, [("meat", "act")], n_boot=100)
    assert set(results["tasks"]["transfer_cube"]["table1"]) == {"act"}
    assert results["tasks"]["transfer_cube"]["differences"] == []
    assert data == before


# --- the real CLIs --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_tiny_plan_end_to_end_with_the_real_clis(tmp_path, capsys):
    models = {
        "act": {"type": "act"},
        "meat": {"type": "meat"},
        "broken": {"type": "act", "flags": {"no_such_field": 1}},  # lerobot-train rejects it
    }
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(minimal_plan(models=models)))
    out = tmp_path / "out"
    assert experiment.main(["run", str(plan_path), "--output-dir", str(out), "--no-progress"]) == 0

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

    # Second sitting: finished runs keep their status and logs untouched; the failed one is not retried.
    logs = {m: (runs / m / "seed_0" / "train.stdout.log").stat().st_mtime_ns for m in ("act", "meat")}
    capsys.readouterr()
    argv = ["run", str(plan_path), "--output-dir", str(out), "--no-progress", "--skip-failed"]
    assert experiment.main(argv) == 0
    assert "3 runs: 2 done (3 skipped" in capsys.readouterr().out
    for model in ("act", "meat"):
        assert json.loads((runs / model / "seed_0" / "status.json").read_text()) == statuses[model]
        assert (runs / model / "seed_0" / "train.stdout.log").stat().st_mtime_ns == logs[model]
