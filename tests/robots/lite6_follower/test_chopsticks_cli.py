"""Chopsticks on the simulated Lite 6 through LeRobot's own commands, as subprocesses: `lerobot-record` with
the scripted leader, `lerobot-train --policy.type=meat` on the demos, its deployment (`lerobot-record
--policy.path`, or `lerobot-rollout` on LeRobot 0.5+) logging a trial per episode, `lerobot-meat-trials
report` printing Table 4, and `lerobot-meat-routing` replaying the demos against their grasp-cycle phases."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from helpers import DEPLOYMENT_PREFIX, LEROBOT_DEPLOYS_WITH_ROLLOUT, deploy_command, train_command
from lerobot_meat.chopsticks.scene import ChopsticksLayout, object_state_keys
from lerobot_meat.robots.lite6.arm import KEYS

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
CAMERAS = (
    "{side: {type: lite6_sim, width: 64, height: 48, fps: 20}, "
    "front: {type: lite6_sim, width: 64, height: 48, fps: 20}}"
)
# The scripted demonstration takes about 20.4 s of simulated time; the stage detector has seen both rods put
# before that. A loaded machine makes the follower's physics drop time (an observation more than 0.25 s after
# the last), and the demonstrator slows with it: on a slow 2-core machine with the other test worker busy,
# 21 s of recording reached only the first grasp. The episode has room for half of its time dropped.
DEMO_S = 42


def robot(log: Path, model: str, seconds: float | None) -> list[str]:
    """The simulated follower with the Chopsticks scene and the rods' positions in its state: a layout per
    `seconds`-long episode (None: one layout while connected), a trial per layout logged to `log`."""
    return [
        "--robot.type=lite6_follower",
        "--robot.backend=mujoco",
        f"--robot.cameras={CAMERAS}",
        "--robot.scene=chopsticks",
        "--robot.scene_state=true",
        *([f"--robot.episode_time_s={seconds}"] if seconds is not None else []),
        "--robot.reset_time_s=0",
        f"--robot.trial_log={log}",
        f"--robot.trial_model={model}",
    ]


LEADER = [
    "--teleop.type=lite6_leader",
    "--teleop.backend=mujoco",
    "--teleop.end_effector_input=trajectory",
    "--teleop.script=chopsticks",
]


def record_flags(root: Path, repo_id: str, episodes: int, seconds: float) -> list[str]:
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        "--dataset.fps=20",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={seconds}",
        "--dataset.reset_time_s=0",
        "--dataset.single_task=Pick up each chopstick and put it into the cup.",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
    ]


def run(cmd: list[str], cwd: Path, timeout: int = 300) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["HF_HOME"] = str(cwd / "hf_home")  # LeRobot creates calibration folders under it
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{output[-4000:]}"
    return output


def read_log(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()]


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    """Two scripted demonstrations recorded by `lerobot-record`, and their trial log."""
    cwd = tmp_path_factory.mktemp("chopsticks")
    log = cwd / "demos.jsonl"
    run(
        [
            str(BIN / "lerobot-record"),
            *robot(log, "scripted", DEMO_S),
            *LEADER,
            *record_flags(cwd / "demos", "local/chopsticks", 2, DEMO_S),
        ],
        cwd,
    )
    return cwd


def test_record_with_the_scripted_leader_puts_both_chopsticks_in_the_cup_on_a_new_layout_each(demos):
    trials = read_log(demos / "demos.jsonl")
    assert [t["model"] for t in trials] == ["scripted", "scripted"]  # one trial per recorded episode
    assert all(t["stage"] >= 3 for t in trials), trials  # at least the first chopstick put
    assert max(t["stage"] for t in trials) == 6, trials  # and both in at least one
    dataset = LeRobotDataset("local/chopsticks", root=demos / "demos", video_backend="pyav")
    assert dataset.num_episodes == 2 and dataset.meta.robot_type == "lite6_follower"
    frames = dataset.hf_dataset.with_format("numpy")
    episode = np.asarray(frames["episode_index"])
    state, action = np.stack(frames["observation.state"]), np.stack(frames["action"])
    assert dataset.meta.features["observation.state"]["names"] == [*KEYS, *object_state_keys()]
    assert state.shape[1] == 19 and action.shape[1] == 7
    starts = [int(np.argmax(episode == e)) for e in range(2)]
    # Each episode starts at home with the gripper open: the follower reset the arm for the new layout.
    for start in starts:
        assert np.abs(state[start, :6] - [0, 0, 1.57, 0, 1.57, 0]).max() < 1e-3 and state[start, 6] == 0
    assert set(action[:, 6].tolist()) == {0.0, 1.0}  # the demonstrator grasped
    # Another layout, another demonstration: the arm goes elsewhere three seconds in (over the first rod),
    # and the state says where that layout's rods are.
    over = [state[start + 3 * 20, :6] for start in starts]
    assert np.abs(over[0] - over[1]).max() > 0.05
    for k, start in enumerate(starts):
        centers = state[start, 7:].reshape(2, 2, 3).mean(axis=1)[:, :2]
        assert centers == pytest.approx(np.asarray(ChopsticksLayout.sample(k).centers), abs=1e-3)
    image = dataset[starts[1]]["observation.images.front"]
    assert tuple(image.shape) == (3, 48, 64) and float(image.std()) > 0.01


def test_meat_trained_on_the_demos_is_deployed_and_scored_as_table4(demos, tmp_path):
    out = tmp_path / "train"
    run(train_command(demos / "demos", "local/chopsticks", out), tmp_path)
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    log = tmp_path / "trials.jsonl"
    repo_id = f"local/{DEPLOYMENT_PREFIX}chopsticks"
    if LEROBOT_DEPLOYS_WITH_ROLLOUT:
        # lerobot-rollout observes the arm before its first episode and drives it home between episodes, so
        # the follower cannot keep a layout per episode in step with it: one layout per command instead.
        roots = [tmp_path / f"eval_{k}" for k in range(2)]
        for k, root in enumerate(roots):
            follower = [*robot(log, "MEAT", None), f"--robot.scene_seed={k}"]
            run(deploy_command(follower, checkpoint, record_flags(root, repo_id, 1, 1.5), fps=20), tmp_path)
    else:
        roots = [tmp_path / "eval"]
        flags = record_flags(roots[0], repo_id, 2, 1.5)
        run(deploy_command(robot(log, "MEAT", 1.5), checkpoint, flags, fps=20), tmp_path)
    trials = read_log(log)
    assert len(trials) == 2 and all(t["task"] == "lite6_chopsticks" and t["model"] == "MEAT" for t in trials)
    assert all(0 <= t["stage"] <= 6 for t in trials)
    episodes = [LeRobotDataset(repo_id, root=root, video_backend="pyav").num_episodes for root in roots]
    assert sum(episodes) == 2
    report = run(
        [
            sys.executable,
            "-m",
            "lerobot_meat.evaluation.trials_cli",
            "report",
            f"--log={log}",
            "--table=table4",
        ],
        tmp_path,
    )
    assert "chopsticks: 1st Locate" in report and "| MEAT |" in report and "MEAT chopsticks 2" in report

    # The recording has no phase column: the routing report labels its frames by the gripper's grasp cycles.
    routing = tmp_path / "routing"
    run(
        [
            str(BIN / "lerobot-meat-routing"),
            f"--policy.path={checkpoint}",
            f"--dataset.root={demos / 'demos'}",
            "--dataset.repo_id=local/chopsticks",
            "--dataset.gripper_phases=true",
            "--dataset.video_backend=pyav",
            "--episodes=2",
            f"--output_dir={routing}",
            "--progress=false",
        ],
        tmp_path,
    )
    metrics = json.loads((routing / "metrics.json").read_text())
    # At least the first rod was put in each demonstration: reached for, held, let go.
    assert metrics["phase_names"][:3] == ["reach_1", "hold_1", "reach_2"]
    usage = json.loads((routing / "usage_by_phase.json").read_text())
    assert {row["phase_name"] for row in usage} == set(metrics["phase_names"])
