"""`compare`: one model pair's differences across plans, by the number of tasks each plan task pools."""

import json

import pytest

from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.experiments import aggregate_plan, execute_plan, parse_plan
from lerobot_meat.experiments.cli import main
from lerobot_meat.experiments.compare import compare_plans
from lerobot_meat.experiments.store import RunStore

MEMBERS = ["metaworld_reach", "metaworld_push"]


def metaworld_plan(plan_dict: dict, name: str, tasks: list[str], groups: dict) -> dict:
    plan = json.loads(json.dumps(plan_dict))
    plan.update(name=name, tasks=tasks, task_groups=groups, seeds=[0, 1])
    plan["dataset"].update(task_code=True, episode_length=None)
    plan["eval"].update(env_type="mw_state")
    plan["chunk_error"] = {"enabled": True, "episodes": 2, "seed": 2000}
    return plan


def make_meat_better(store: RunStore, plan) -> None:
    """After the fake CLIs (which give every model the same results): MEAT succeeds in every episode and its
    held-out error is halved, so MEAT - ACT is known in sign."""
    for run in plan.runs():
        if run.model != "meat":
            continue
        directory = store.run_dir(run)
        for info in directory.glob("eval*_info.json"):
            data = json.loads(info.read_text())
            for task in data["per_task"]:
                task["metrics"]["max_rewards"] = [1.0] * len(task["metrics"]["max_rewards"])
            info.write_text(json.dumps(data))
        path = directory / "chunk_error.json"
        errors = ChunkErrors.load(path)
        errors.episode_sums = errors.episode_sums / 2
        errors.save(path)


@pytest.fixture
def two_plans(plan_dict, tmp_path, fake_clis, quiet):
    """A one-task plan and a two-task plan, executed with the fake CLIs, each in its own store."""
    written = []
    for name, tasks, groups in (("two", ["mt2"], {"mt2": MEMBERS}), ("one", ["metaworld_push"], {})):
        data = metaworld_plan(plan_dict, name, tasks, groups)
        plan = parse_plan(data)
        store = RunStore(tmp_path / name)
        statuses = execute_plan(plan, store.root, executor=quiet(fake_clis(rewards=[1.0, 0.0])))
        assert all(status.done for status in statuses.values()), statuses
        make_meat_better(store, plan)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(data))
        written.append((plan, store.root, path))
    return written


def test_each_plan_task_is_compared_as_its_aggregate_does(two_plans):
    compared = compare_plans([(plan, store) for plan, store, _ in two_plans], "meat", "act")
    expected = [("one", "metaworld_push", 1), ("two", "mt2", 2)]
    assert [(c.plan, c.task, c.n_tasks) for c in compared] == expected
    for c, (plan, store) in zip(compared, [(p, s) for p, s, _ in reversed(two_plans)], strict=True):
        results = aggregate_plan(plan, store).tasks[c.task]
        (success,) = results.differences
        assert c.success == success.interval and c.success.difference_pp == pytest.approx(50.0)
        (chunk,) = [d for d in results.chunk_error.differences if d.region == "all"]
        assert c.chunk_error == chunk and c.chunk_error.difference < 0
        assert c.chunk_error.n_seeds == (2, 2)


def test_compare_prints_the_table_and_draws_the_figure(two_plans, tmp_path, capsys):
    plans = ",".join(str(path) for _, _, path in two_plans)
    stores = ",".join(str(store) for _, store, _ in two_plans)
    figure = tmp_path / "sweep.png"
    argv = ["compare", f"--plans=[{plans}]", f"--stores=[{stores}]", f"--figure={figure}"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert [row.split(" | ")[2] for row in rows] == ["metaworld_push", "mt2"]
    assert all("+50.0 [" in row and "2 vs 2" in row for row in rows)
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("flags", "refused"),
    [
        (["--model=dense_act"], "has no model ['dense_act']"),
        (["--region=tail"], "region must be one of"),
        (["--stores=[a]"], "--stores needs one store per plan (2)"),
        (["--model=act", "--reference=act"], "model and reference are both 'act'"),
        (["--model=act", "--reference=meat"], "does not compare act with meat"),
    ],
)
def test_bad_comparisons_are_refused_by_flag(two_plans, flags, refused, capsys):
    plans = ",".join(str(path) for _, _, path in two_plans)
    assert main(["compare", f"--plans=[{plans}]", *flags]) == 2
    assert refused in capsys.readouterr().err
