"""Stage-wise success (Table 1) from hand-written eval_info.json files."""

import json

import pytest

from lerobot_meat.evaluation.stage_success import aggregate_runs, max_rewards_from_eval_info, stage_rates
from lerobot_meat.evaluation.stages_cli import main


def write_eval_info(path, max_rewards):
    path.write_text(json.dumps({"per_task": [{"task_group": "aloha", "task_id": 0,
                                               "metrics": {"max_rewards": max_rewards}}]}))  # fmt: skip
    return path


def test_stage_rates_count_episodes_reaching_each_stage():
    assert stage_rates([0, 1, 2, 4, 4], max_stage=4) == {1: 0.8, 2: 0.6, 3: 0.4, 4: 0.4}
    with pytest.raises(ValueError):
        stage_rates([], max_stage=4)


def test_runs_aggregate_as_mean_and_sample_std(tmp_path):
    runs = [max_rewards_from_eval_info(write_eval_info(tmp_path / f"{i}.json", r))
            for i, r in enumerate([[4, 4, 2, 0], [4, 1, 1, 0]])]  # fmt: skip
    table = aggregate_runs(runs, "transfer_cube")
    touch, lift, transfer = (table.columns[k] for k in ("Touch", "Lift", "Transfer"))
    assert touch.per_run == [75.0, 75.0] and touch.std == 0.0
    assert lift.per_run == [75.0, 25.0] and lift.mean == 50.0
    assert lift.std == pytest.approx(35.355, abs=1e-3)  # sample std of 75, 25
    assert transfer.mean == 37.5
    insertion = aggregate_runs(runs, "insertion")
    assert list(insertion.columns) == ["Grasp", "Contact", "Insert"]
    assert insertion.columns["Contact"].per_run == [50.0, 25.0]
    with pytest.raises(ValueError, match="task must be one of"):
        aggregate_runs(runs, "stacking")


def test_cli_prints_markdown_and_writes_json(tmp_path, capsys):
    a = write_eval_info(tmp_path / "a.json", [4, 3, 0])
    b = write_eval_info(tmp_path / "b.json", [4, 4, 4])
    assert main([f"--eval_info=[{a},{b}]", "--task=transfer_cube", "--label=MEAT"]) == 0
    out = capsys.readouterr().out
    assert "| MEAT | 83.3 ± 23.6 | 83.3 ± 23.6 | 66.7 ± 47.1 |" in out
    assert out.startswith("| model | Touch | Lift | Transfer |")
    out_dir = tmp_path / "tables"
    assert main([f"--eval_info=[{a}]", "--task=insertion", "--format=json", f"--output_dir={out_dir}"]) == 0
    assert json.loads((out_dir / "stages.json").read_text())["columns"]["Contact"]["mean"] == pytest.approx(
        66.667, 1e-3
    )
    capsys.readouterr()
    assert main([f"--eval_info=[{tmp_path / 'missing.json'}]", "--task=insertion"]) == 2
    assert "--eval_info: file(s) not found" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "refused"),
    [
        (["--task=transfer_cube"], "--eval_info"),
        (["--eval_info=[a.json]", "--task=stacking"], "--task must be one of"),
        (["--eval_info=[a.json]", "--task=transfer_cube", "--format=csv"], "--format must be one of"),
        (["a.json", "--task=transfer_cube"], "unrecognized arguments: a.json"),
        (["--eval_info=[a.json]", "--task=transfer_cube", "--output=t.md"], "unrecognized arguments"),
    ],
    ids=["missing", "task", "format", "positional", "old-flag"],
)
def test_a_bad_flag_is_one_line_and_exit_2(flags, refused, capsys):
    assert main(flags) == 2
    err = capsys.readouterr().err
    assert err.startswith("lerobot-meat-stages: error: ") and refused in err and err.count("\n") == 1, err


def test_a_malformed_eval_info_is_named_and_an_output_onto_an_input_is_refused(tmp_path, capsys):
    good = write_eval_info(tmp_path / "good.json", [4, 3, 0])
    broken = tmp_path / "broken.json"
    broken.write_text('{"per_task": [')
    assert main([f"--eval_info=[{good},{broken}]", "--task=transfer_cube"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{broken} is not valid JSON" in err, err
    # --output_dir whose stages.md is an input would replace it
    table = tmp_path / "stages.md"
    table.write_text(good.read_text())
    before = table.read_text()
    assert main([f"--eval_info=[{table}]", "--task=transfer_cube", f"--output_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"--output_dir={table} is the input {table}" in err, err
    assert table.read_text() == before


def test_kitchen_p1_to_p4_from_hand_written_max_rewards():
    from lerobot_meat.evaluation.stage_success import aggregate_runs

    # subtasks completed per episode: 0, 1, 2, 4 and 4, 3
    table = aggregate_runs([[0, 1, 2, 4], [4, 3]], "franka_kitchen")
    assert {name: column.per_run for name, column in table.columns.items()} == {
        "p1": [75.0, 100.0], "p2": [50.0, 100.0], "p3": [25.0, 100.0], "p4": [25.0, 50.0],
    }  # fmt: skip


def test_kitchen_subtask_rates_from_a_subtask_log(tmp_path):
    import json

    import pytest

    from lerobot_meat.evaluation.stage_success import subtask_rates
    from lerobot_meat.tasks import KITCHEN_COMPLETE_TASKS

    # The env's default: D4RL's complete set; the table's columns keep the log's order.
    tasks = list(KITCHEN_COMPLETE_TASKS)
    log = tmp_path / "subtasks.jsonl"
    episodes = [
        [True, False, False, False], [True, True, True, True], [False, False, True, False],
        [True, False, False, True],
    ]  # fmt: skip
    lines = [json.dumps({"seed": i, "tasks": tasks, "completed": flags}) for i, flags in enumerate(episodes)]
    log.write_text("\n".join(lines) + "\n")
    rates = subtask_rates(log)
    assert rates.rates == {"microwave": 75.0, "kettle": 25.0, "light switch": 50.0, "slide cabinet": 50.0}
    assert rates.n_episodes == 4
    table = rates.to_markdown()
    assert (
        "| microwave | kettle | light switch | slide cabinet |" in table
        and "| 75.0 | 25.0 | 50.0 | 50.0 |" in table
    )
    log.write_text(json.dumps({"tasks": tasks, "completed": [True]}) + "\n")
    with pytest.raises(ValueError, match="line 1"):
        subtask_rates(log)
