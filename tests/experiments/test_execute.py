"""Executing a plan across several invocations: failures are recorded, finished runs never redone."""

import json
from pathlib import Path

from lerobot_meat.experiments import aggregate_plan, dry_run, execute_plan, parse_plan
from lerobot_meat.experiments.report import write_results
from lerobot_meat.experiments.store import RunStore


def test_failed_recording_and_failed_run_do_not_stop_the_plan(tmp_path, plan_dict, fake_clis, quiet):
    plan_dict.update(tasks=["transfer_cube", "insertion"])
    plan_dict["models"]["broken"] = {"type": "act"}
    plan = parse_plan(plan_dict)
    fake = fake_clis(
        fail={"--task=insertion": "RuntimeError: no episode was saved", "broken/seed_0/train": "bad"}
    )
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake))
    assert {k: v.status for k, v in statuses.items()} == {
        "transfer_cube/act/seed_0": "done",
        "transfer_cube/meat/seed_0": "done",
        "transfer_cube/broken/seed_0": "failed",
        "insertion/act/seed_0": "failed",
        "insertion/meat/seed_0": "failed",
        "insertion/broken/seed_0": "failed",
    }
    assert "no episode was saved" in statuses["insertion/meat/seed_0"].error
    assert statuses["transfer_cube/broken/seed_0"].failed_stage == "train"
    # The recorder is tried once per task and invocation, not once per run.
    assert fake.names().count("lerobot-meat-scripted") == 2
    assert parse_plan(json.loads((tmp_path / "plan.json").read_text())) == plan

    results = aggregate_plan(plan, tmp_path, n_boot=200)
    assert set(results.tasks["transfer_cube"].table1) == {"act", "meat"}
    assert results.tasks["insertion"].table1 == {}
    assert len(results.failed) == 4
    assert results.tasks["transfer_cube"].table3["meat"].figures["effective_experts"].mean == 3.5

    # A second invocation: finished runs are not touched, only failed ones are retried.
    fake2 = fake_clis()
    again = execute_plan(plan, tmp_path, executor=quiet(fake2))
    assert again["transfer_cube/act/seed_0"].skipped
    assert not any("transfer_cube/act/" in " ".join(c) for c in fake2.calls)
    assert all(status.done for status in again.values())
    fake3 = fake_clis()
    execute_plan(plan, tmp_path, executor=quiet(fake3))
    assert fake3.calls == []


def test_failed_runs_are_not_retried_when_told_so(tmp_path, plan_dict, fake_clis, quiet):
    plan = parse_plan(plan_dict)
    execute_plan(plan, tmp_path, executor=quiet(fake_clis(fail={"--policy.type=act": "bad"})))
    fake = fake_clis()
    statuses = execute_plan(plan, tmp_path, retry_failed=False, executor=quiet(fake))
    assert statuses["transfer_cube/act/seed_0"].skipped and not statuses["transfer_cube/act/seed_0"].done
    assert fake.calls == []


def test_a_failed_run_resumes_at_its_failed_stage(tmp_path, plan_dict, fake_clis, quiet):
    plan = parse_plan(plan_dict)
    execute_plan(plan, tmp_path, executor=quiet(fake_clis(fail={"lerobot-eval": "boom"})))
    fake = fake_clis()
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake))
    assert statuses["transfer_cube/meat/seed_0"].skipped_stages == ["train"]
    # Resuming is the behaviour: the finished training is not run again.
    assert fake.names() == ["lerobot-eval", "lerobot-eval", "lerobot-meat-routing"]


def test_an_interrupted_training_is_started_afresh(tmp_path, plan_dict, fake_clis, quiet):
    plan = parse_plan(plan_dict)
    leftover = RunStore(tmp_path).run_dir(parse_plan(plan_dict).runs()[0]) / "train" / "checkpoints"
    leftover.mkdir(parents=True)  # a killed lerobot-train: an output dir without the last checkpoint
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake_clis()))
    assert statuses["transfer_cube/act/seed_0"].done  # the fake train, like the real one, needs a fresh dir


def test_only_selects_runs_by_glob(tmp_path, plan_dict, fake_clis, quiet):
    plan_dict["seeds"] = [0, 1]
    statuses = execute_plan(
        parse_plan(plan_dict), tmp_path, only=["*/meat/seed_1"], executor=quiet(fake_clis())
    )
    assert list(statuses) == ["transfer_cube/meat/seed_1"]
    assert not (tmp_path / "runs" / "transfer_cube" / "act").exists()


def test_dry_run_writes_nothing(tmp_path, plan_dict):
    lines: list[str] = []
    plan = parse_plan(plan_dict)
    dry_run(plan, RunStore(tmp_path / "out"), plan.runs(), log=lines.append)
    assert not (tmp_path / "out").exists()
    assert sum("lerobot-train" in line for line in lines) == 2
    assert (
        lines[0].startswith("# dataset transfer_cube record\n")
        and Path(lines[0].split()[4]).name == "lerobot-meat-scripted"
    )


def test_a_robomimic_plan_converts_its_sources_and_reports_table2(tmp_path, plan_dict, fake_clis, quiet):
    observation = {"cameras": ["agentview"], "image_height": 32, "image_width": 32}
    plan_dict.update(tasks=["tool_hang"], seeds=[0, 1], success_summary="seeds", observation=observation)
    plan_dict["dataset"] = {"source": {"tool_hang": "ph/low_dim_v15.hdf5"}, "num_episodes": 2}
    plan_dict["eval"].update(env_type="robomimic", flags=["--eval.use_async_envs=true"])
    plan = parse_plan(plan_dict)
    fake = fake_clis(rewards=[1.0, 0.0, 0.0, 0.0])
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake))
    assert {status.status for status in statuses.values()} == {"done"}
    converts = [cmd for cmd in fake.calls if cmd[1:3] == ["-m", "lerobot_meat.datasets.convert"]]
    assert len(converts) == 1 and converts[0][3:5] == ["--format=robomimic", "--source=ph/low_dim_v15.hdf5"]
    evaluation = next(cmd for cmd in fake.calls if cmd[0].endswith("lerobot-eval"))
    assert "--env.type=robomimic" in evaluation and evaluation[-1] == "--eval.use_async_envs=true"
    results = aggregate_plan(plan, tmp_path, n_boot=100)
    row = results.tasks["tool_hang"].table2["meat"]
    assert (row.highest, row.average, row.seeds) == (25.0, 25.0, [0, 1])
    dry = []
    dry_run(plan, RunStore(tmp_path), plan.runs(), log=dry.append)
    assert "lerobot_meat.datasets.convert --format=robomimic --source=ph/low_dim_v15.hdf5" in dry[0]


def test_the_chunk_error_stage_records_held_out_episodes_once_and_reports_per_third(
    tmp_path, plan_dict, fake_clis, quiet
):
    plan_dict["seeds"] = [0, 1]
    plan_dict["chunk_error"] = {"enabled": True, "episodes": 3, "seed": 5000}
    plan = parse_plan(plan_dict)
    runner = fake_clis()
    statuses = execute_plan(plan, tmp_path, executor=quiet(runner))
    assert all(status.done for status in statuses.values())
    # One held-out recording per task, on the plan's held-out seeds, before any training.
    heldout = [cmd for cmd in runner.calls if any("_heldout" in arg for arg in cmd) and "scripted" in cmd[0]]
    assert len(heldout) == 1 and "--seed=5000" in heldout[0] and "--dataset.num_episodes=3" in heldout[0]
    assert runner.names().index("lerobot-meat-scripted") < runner.names().index("lerobot-train")
    assert runner.names().count("lerobot-meat-chunk-error") == 4  # every run
    write_results(plan, tmp_path)
    results = json.loads((tmp_path / "results.json").read_text())["tasks"]["transfer_cube"]["chunk_error"]
    assert results["models"]["meat"]["n_seeds"] == 2
    assert {d["region"] for d in results["differences"]} == {"near", "middle", "distal", "all"}
    assert "Held-out chunk error by position" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "chunk_error_transfer_cube.png").is_file()
    # A second invocation finds everything complete and runs nothing.
    runner.calls.clear()
    execute_plan(plan, tmp_path, executor=quiet(runner))
    assert runner.calls == []


def test_runs_done_before_the_chunk_error_stage_are_named_not_dropped(tmp_path, plan_dict, write_run):
    plan_dict["chunk_error"] = {"enabled": True, "episodes": 3, "seed": 5000}
    plan = parse_plan(plan_dict)
    write_run(tmp_path, "transfer_cube", "act", 0, [4.0, 0.0])  # done, with no chunk_error.json
    write_results(plan, tmp_path)
    results = json.loads((tmp_path / "results.json").read_text())["tasks"]["transfer_cube"]
    assert results["chunk_error_missing"] == ["transfer_cube/act/seed_0"] and "chunk_error" not in results
    assert "Done runs without a chunk-error file" in (tmp_path / "results.md").read_text()
