"""Ctrl-C on the evaluation commands that only read: one line on stderr, exit status 130, no traceback."""

import json

import pytest

from lerobot_meat.evaluation import stages_cli, trials_cli


def interrupted(*args, **kwargs):
    raise KeyboardInterrupt


@pytest.mark.parametrize("command", ["stages", "trials report"])
def test_ctrl_c_is_one_line_and_exit_130(command, tmp_path, monkeypatch, capsys):
    if command == "stages":
        info = tmp_path / "eval_info.json"
        info.write_text(json.dumps({"per_task": [{"metrics": {"max_rewards": [4, 0]}}]}))
        monkeypatch.setattr(stages_cli, "aggregate_runs", interrupted)
        code = stages_cli.main([f"--eval_info=[{info}]", "--task=transfer_cube"])
    else:
        log = tmp_path / "trials.jsonl"
        log.write_text("")
        monkeypatch.setattr(trials_cli, "read_trials", interrupted)
        code = trials_cli.main(["report", f"--log={log}", "--table=table4"])
    assert code == 130
    assert capsys.readouterr().err == f"lerobot-meat-{command}: interrupted\n"
