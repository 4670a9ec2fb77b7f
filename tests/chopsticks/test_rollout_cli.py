"""`lerobot-meat-chopsticks`: the scripted demonstrator scored with Table 4's stages, through the installed
command (the simulator is real)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": "egl"}


@pytest.mark.slow
def test_one_scripted_episode_is_logged_as_a_trial_and_tabled(tmp_path):
    log = tmp_path / "trials.jsonl"
    command = [str(BIN / "lerobot-meat-chopsticks"), "--episodes=1", f"--log={log}", "--model=demo"]
    result = subprocess.run(command, capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    (trial,) = [json.loads(line) for line in log.read_text().splitlines()]
    assert trial["task"] == "lite6_chopsticks" and trial["model"] == "demo" and trial["stage"] == 6
    assert "| demo |" in result.stdout and "efforts" in result.stdout


def test_no_episodes_is_refused_in_one_line_with_exit_status_2(tmp_path):
    command = [str(BIN / "lerobot-meat-chopsticks"), "--episodes=0", f"--log={tmp_path / 'trials.jsonl'}"]
    result = subprocess.run(command, capture_output=True, text=True, env=ENV, timeout=120)
    assert result.returncode == 2 and "--episodes must be at least 1, got 0" in result.stderr
    assert not (tmp_path / "trials.jsonl").exists()


def test_ctrl_c_is_one_line_with_exit_status_130_and_flags_take_underscored_names(monkeypatch, capsys):
    from lerobot_meat.chopsticks import rollout

    def interrupted(episodes, log, model):
        assert (episodes, log, model) == (3, None, "scripted")
        raise KeyboardInterrupt

    monkeypatch.setattr(rollout, "roll_out", interrupted)
    assert rollout.main(["--episodes=3"]) == 130
    assert capsys.readouterr().err == (
        "lerobot-meat-chopsticks: interrupted; the trials logged so far stay in --log\n"
    )
    assert rollout.main(["--num_episodes=3"]) == 2  # not a field: one line, no traceback
    assert capsys.readouterr().err.startswith("lerobot-meat-chopsticks: error: ")
