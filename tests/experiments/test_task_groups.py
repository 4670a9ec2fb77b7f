"""Task groups: several MetaWorld tasks recorded into one dataset, trained on together and evaluated one by
one, reported per task and pooled."""

import json

import pytest

from lerobot_meat.experiments import aggregate_plan, execute_plan, parse_plan
from lerobot_meat.experiments.commands import record_command, run_commands
from lerobot_meat.experiments.decoding import PlanError
from lerobot_meat.experiments.report import results_markdown
from lerobot_meat.experiments.stages import run_stages
from lerobot_meat.experiments.store import RunStore

MEMBERS = ["metaworld_reach", "metaworld_push"]


@pytest.fixture
def group_plan(plan_dict) -> dict:
    plan_dict.update(tasks=["mt2"], task_groups={"mt2": list(MEMBERS)})
    plan_dict["dataset"].update(task_code=True, episode_length=None)
    plan_dict["eval"].update(env_type="mw_state")
    return plan_dict


def test_a_group_is_recorded_at_once_and_evaluated_per_task(group_plan, tmp_path):
    plan = parse_plan(group_plan)
    assert plan.members("mt2") == MEMBERS and plan.evaluated_tasks() == MEMBERS
    assert plan.task_spec("mt2").name == "metaworld_reach"
    store = RunStore(tmp_path)
    record = record_command(plan, store, "mt2")
    assert '--tasks=["metaworld_reach", "metaworld_push"]' in record and "--task_code=true" in record
    assert not any(arg.startswith("--task=") for arg in record)
    (run,) = [run for run in plan.runs() if run.model == "meat"]
    commands = run_commands(plan, store, run)
    assert [name for name in commands if name.startswith("eval")] == [f"eval.{m}" for m in MEMBERS]
    push = commands["eval.metaworld_push"]
    assert "--env.task=metaworld-push-v3" in push and "--env.task_code=true" in push
    assert f"--output_dir={store.run_dir(run) / 'eval.metaworld_push'}" in push
    assert "--dataset.repo_id=local/mt2" in commands["train"]
    # routing by task: the first episode of each task (the recorder writes task 0's, then task 1's), and the
    # recorder gives task i of the group the task index i
    assert "--episodes=[0, 2]" in commands["routing"]
    assert commands["routing"][-2:] == [
        "--dataset.phase_column=task_index",
        '--dataset.phase_names=["metaworld_reach", "metaworld_push"]',
    ]
    stages = {stage.name: stage for stage in run_stages(plan, store, run)}
    assert stages["eval.metaworld_push"].output == store.run_dir(run) / "eval.metaworld_push_info.json"


@pytest.mark.parametrize(
    ("change", "refused"),
    [
        ({"task_groups": {"mt2": ["metaworld_reach"]}}, "two or more distinct registry tasks"),
        (
            {"task_groups": {"mt2": ["metaworld_reach", "transfer_cube"]}},
            "MetaWorld tasks (env type mw_state)",
        ),
        ({"task_groups": {"insertion": MEMBERS}, "tasks": ["insertion"]}, "a group's name is not a registry"),
        ({"tasks": ["mt3"]}, "neither a task of"),
    ],
    ids=["one-task", "not-metaworld", "name-clash", "unknown"],
)
def test_bad_groups_are_refused_by_field(group_plan, change, refused):
    group_plan.update(change)
    with pytest.raises(PlanError, match="task_groups|tasks") as raised:
        parse_plan(group_plan)
    assert refused in str(raised.value)


def test_a_task_code_is_for_metaworld_tasks(plan_dict):
    plan_dict["dataset"]["task_code"] = True
    with pytest.raises(PlanError, match="dataset.task_code"):
        parse_plan(plan_dict)


def test_results_per_task_and_pooled(group_plan, tmp_path, fake_clis, quiet):
    plan = parse_plan(group_plan)
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake_clis(rewards=[1.0, 0.0, 0.0, 1.0])))
    assert all(status.done for status in statuses.values()), statuses
    results = aggregate_plan(plan, tmp_path, n_boot=200)
    assert list(results.tasks) == ["mt2/metaworld_reach", "mt2/metaworld_push", "mt2"]
    for member in MEMBERS:
        table = results.tasks[f"mt2/{member}"].table1["meat"].table
        assert table.n_episodes == [4] and table.columns["Success"].mean == 50.0
    pooled = results.tasks["mt2"].table1["meat"].table
    assert pooled.n_episodes == [8] and pooled.columns["Success"].mean == 50.0
    assert results.stage_task("mt2") == "metaworld_reach"
    text = results_markdown(results, "tiny")
    assert "## mt2: its tasks' episodes pooled" in text and "## mt2/metaworld_push\n" in text


def test_a_task_alone_and_the_same_task_in_a_group_are_reported_apart(group_plan, tmp_path, fake_clis, quiet):
    """Push trained alone and push evaluated after training on the group are different runs' episodes."""
    group_plan["tasks"] = ["metaworld_push", "mt2"]
    plan = parse_plan(group_plan)
    statuses = execute_plan(plan, tmp_path, executor=quiet(fake_clis(rewards=[1.0, 1.0, 1.0, 1.0])))
    assert all(status.done for status in statuses.values()), statuses
    run = next(run for run in plan.runs() if run.task == "mt2")
    grouped = RunStore(tmp_path).run_dir(run)
    info = json.loads((grouped / "eval.metaworld_push_info.json").read_text())
    info["per_task"][0]["metrics"]["max_rewards"] = [0.0, 0.0, 0.0, 0.0]
    (grouped / "eval.metaworld_push_info.json").write_text(json.dumps(info))

    results = aggregate_plan(plan, tmp_path, n_boot=200)
    assert list(results.tasks) == ["metaworld_push", "mt2/metaworld_reach", "mt2/metaworld_push", "mt2"]
    success = {key: results.tasks[key].table1[run.model].table.columns["Success"].mean
               for key in results.tasks}  # fmt: skip
    assert success == {"metaworld_push": 100.0, "mt2/metaworld_reach": 100.0, "mt2/metaworld_push": 0.0,
                       "mt2": 50.0}  # fmt: skip
    assert results.pooled == ["mt2"] and results.stage_task("mt2/metaworld_push") == "metaworld_push"
    text = results_markdown(results, "tiny")
    assert "## metaworld_push\n" in text and "## mt2/metaworld_push\n" in text


def test_seeds_needed_for_a_group_and_for_one_of_its_tasks(group_plan, tmp_path, fake_clis, quiet, capsys):
    from lerobot_meat.experiments.cli import main

    group_plan["seeds"] = [0, 1]
    plan = parse_plan(group_plan)
    execute_plan(plan, tmp_path, executor=quiet(fake_clis(rewards=[1.0, 0.0, 0.0, 1.0])))
    plan_file = tmp_path / "plan.yaml"
    plan_file.write_text(json.dumps(group_plan))
    for task, episodes in (("mt2", 8), ("mt2/metaworld_push", 4)):
        capsys.readouterr()
        assert main(["seeds", f"--plan={plan_file}", f"--output_dir={tmp_path}", f"--task={task}"]) == 0
        assert f"{episodes} episodes" in capsys.readouterr().out
    for task in ("metaworld_door_open", "metaworld_push"):  # not in the plan; the group's push is mt2/...
        capsys.readouterr()
        assert main(["seeds", f"--plan={plan_file}", f"--output_dir={tmp_path}", f"--task={task}"]) == 2
        assert "'mt2/metaworld_push'" in capsys.readouterr().err
