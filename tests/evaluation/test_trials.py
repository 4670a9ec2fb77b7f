"""Real-trial bookkeeping on hand-written trials: the Table 4 / 5 tables and Fig. 12's efforts."""

import pytest

from lerobot_meat.evaluation.trials import (
    Trial,
    append_trial,
    efforts,
    efforts_markdown,
    read_trials,
    stage_tables,
    table_markdown,
)
from lerobot_meat.evaluation.trials_cli import main


def chopsticks(model, stages, seed=0, efforts_=None):
    return [
        Trial("lite6_chopsticks", model, stage, seed, list(e))
        for stage, e in zip(stages, efforts_, strict=True)
    ]


def test_stage_rates_count_every_trial_that_reached_a_stage():
    # 4 trials: put both (6), lifted the 2nd (5), put the 1st (3), located the 1st only (1).
    trials = chopsticks("MEAT", [6, 5, 3, 1], efforts_=[[1, 1], [2, 3], [1, 5], [5]])
    table = stage_tables(trials)[("MEAT", "lite6_chopsticks")]
    rates = {name: column.mean for name, column in table.columns.items()}
    assert rates == {
        "1st Locate": 100.0,
        "1st Lift": 75.0,
        "1st Put": 75.0,
        "2nd Locate": 50.0,
        "2nd Lift": 50.0,
        "2nd Put": 25.0,
    }
    markdown = table_markdown(trials, "table4")
    assert "| MEAT | 100 | 75 | 75 | 50 | 50 | 25 |" in markdown


def test_seeds_are_runs_with_mean_and_std():
    trials = chopsticks("ACT", [6, 0], seed=0, efforts_=[[1, 1], [5]]) + chopsticks(
        "ACT", [6, 6], seed=1, efforts_=[[1, 1], [1, 2]]
    )
    column = stage_tables(trials)[("ACT", "lite6_chopsticks")].columns["2nd Put"]
    assert column.per_run == [50.0, 100.0] and column.mean == 75.0
    assert column.std == pytest.approx(35.355, abs=1e-3)
    assert "| ACT | 75 ± 35 |" in table_markdown(trials, "table4")


def test_efforts_average_per_object_with_fails_capped():
    trials = chopsticks("MEAT", [6, 5, 3, 1], efforts_=[[1, 1], [2, 3], [1, 5], [5]])
    first, second = efforts(trials, "lite6_chopsticks")["MEAT"]
    assert (first.mean, first.attempted, first.failed) == (pytest.approx((1 + 2 + 1 + 4) / 4), 4, 1)
    assert (second.mean, second.attempted, second.failed) == (pytest.approx((1 + 3 + 4) / 3), 3, 1)
    assert "| MEAT | 2.00 (4, 1) | 2.67 (3, 1) |" in efforts_markdown(trials)


def test_table5_puts_the_tasks_side_by_side_and_marks_missing_ones(tmp_path):
    log = tmp_path / "trials.jsonl"
    for stage in (2, 1, 2, 0):
        append_trial(log, Trial("lite6_plug_insertion", "MEAT", stage))
    append_trial(log, Trial("lite6_sort_pens", "MEAT", 1))
    trials = read_trials(log)
    markdown = table_markdown(trials, "table5")
    assert "| MEAT | 75 | 50 | - | - | - | 100 | - |" in markdown


def test_the_cli_adds_trials_by_stage_name_and_reports(tmp_path, capsys):
    log = tmp_path / "trials.jsonl"
    add = ["add", f"--log={log}", "--task=lite6_chopsticks", "--model=MEAT"]
    assert main([*add, "--stage=put_2", "--efforts=[1,2]"]) == 0
    assert main([*add, "--stage=2", "--efforts=[3]"]) == 0  # a stage by number: lift_1
    assert [(trial.stage, trial.efforts) for trial in read_trials(log)] == [(6, [1, 2]), (2, [3])]
    assert main(["report", f"--log={log}", "--table=table4", f"--output_dir={tmp_path / 'tables'}"]) == 0
    assert "| MEAT | 100 | 100 | 50 | 50 | 50 | 50 |" in (tmp_path / "tables" / "table4.md").read_text()
    capsys.readouterr()
    before = log.read_text()
    named = tmp_path / "logs"  # a log that happens to have the table's file name
    named.mkdir()
    (named / "table4.md").write_text(before)
    bad = {
        "--stage must be a number or one of ['start', 'locate_1'": [*add, "--stage=fly"],
        "--efforts must each be 1..5": [*add, "--stage=put_1", "--efforts=[9]"],
        "--stage must be 0..6 for lite6_chopsticks": [*add, "--stage=7"],
        "--task must be one of ['lite6_chopsticks'": ["add", f"--log={log}", "--task=transfer_cube",
                                                       "--model=M", "--stage=1"],
        "--table must be one of ['table4', 'table5', 'efforts']": ["report", f"--log={log}", "--table=t9"],
        f"--log={tmp_path / 'no.jsonl'} is not a file": ["report", f"--log={tmp_path / 'no.jsonl'}",
                                                         "--table=table4"],
        # The table written over the log would lose every trial.
        f"--output_dir={named / 'table4.md'} is the input {named / 'table4.md'}": [
            "report", f"--log={named / 'table4.md'}", "--table=table4", f"--output_dir={named}"
        ],
    }  # fmt: skip
    for expected, argv in bad.items():
        assert main(argv) == 2, expected
        err = capsys.readouterr().err
        assert expected in err and err.count("\n") == 1, err
    assert log.read_text() == before == (named / "table4.md").read_text()


def test_bad_trials_are_refused_naming_the_line(tmp_path):
    with pytest.raises(ValueError, match="stage must be 0..2"):
        Trial("lite6_plug_insertion", "MEAT", 3)
    with pytest.raises(ValueError, match="simulated"):
        Trial("transfer_cube", "MEAT", 1)
    with pytest.raises(ValueError, match="efforts"):
        Trial("lite6_chopsticks", "MEAT", 1, efforts=[9])
    log = tmp_path / "trials.jsonl"
    log.write_text('{"task": "lite6_stack4", "model": "ACT", "stage": 1}\n{"task": "lite6_stack4"}\n')
    with pytest.raises(ValueError, match=r"trials.jsonl:2: not a trial"):
        read_trials(log)
