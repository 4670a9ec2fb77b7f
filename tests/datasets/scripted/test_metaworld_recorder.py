"""Scripted MetaWorld demonstrations: several tasks in one LeRobotDataset, each frame's task string, only
successful episodes, the features of the mw_state env, and bad tasks refused before anything is written."""

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat.datasets.scripted.cli import main
from lerobot_meat.datasets.scripted.metaworld_recorder import (
    MetaworldRecordingConfig,
    metaworld_tasks,
    record_metaworld_dataset,
)
from lerobot_meat.envs.configs import MetaworldStateEnvConfig
from lerobot_meat.tasks import get_task


def test_two_tasks_in_one_dataset_with_their_task_strings(tmp_path):
    root = tmp_path / "mt2"
    tasks = ("metaworld_reach", "metaworld_drawer_close")
    summary = record_metaworld_dataset(MetaworldRecordingConfig(tasks, root, num_episodes=2, task_code=True))
    assert summary["n_saved"] == summary["n_success"] == 4 and list(summary["per_task"]) == list(tasks)
    assert summary["n_episodes"] == sum(t["n_attempts"] for t in summary["per_task"].values()) >= 4
    for task in tasks:
        rate = summary["per_task"][task]["success_rate"]
        assert summary["per_task"][task]["n_saved"] == 2 and 0 < rate <= 1
    assert json.loads((root / "scripted_summary.json").read_text())["tasks"] == list(tasks)
    dataset = LeRobotDataset("local/mt2", root=root)
    assert dataset.num_episodes == 4
    instructions = [get_task(task).instruction for task in tasks]
    assert sorted(dataset.meta.tasks.index) == sorted(instructions)
    first, last = dataset[0], dataset[dataset.num_frames - 1]
    assert first["task"] == instructions[0] and last["task"] == instructions[1]
    # task i of --tasks is task index i (the harness labels routing by task with it)
    assert first["task_index"].item() == 0 and last["task_index"].item() == 1
    # the features are the env's: a checkpoint trained here runs under --env.type=mw_state unchanged
    env_features = MetaworldStateEnvConfig(task=get_task(tasks[0]).gym_id, task_code=True).features
    assert tuple(first["observation.environment_state"].shape) == env_features["environment_state"].shape
    assert tuple(first["observation.state"].shape) == env_features["agent_pos"].shape
    np.testing.assert_array_equal(first["observation.environment_state"][35:].numpy(), np.eye(10)[0])
    np.testing.assert_array_equal(last["observation.environment_state"][35:].numpy(), np.eye(10)[5])
    # every saved episode reaches success, and its last frames are after it
    stages = np.array([dataset.hf_dataset[i]["reward_stage"].item() for i in range(dataset.num_frames)])
    assert stages[-1] == 1 and stages[0] == 0


def test_the_phase_is_the_experts_gripper_command(tmp_path):
    """Pick-place's expert approaches the puck with the gripper open, then closes it and carries the puck:
    phase 0 then phase 1, named in the feature; reach's expert never closes it."""
    root = tmp_path / "phases"
    record_metaworld_dataset(MetaworldRecordingConfig(("metaworld_pick_place", "metaworld_reach"), root, 1))
    dataset = LeRobotDataset("local/phases", root=root)
    assert dataset.features["phase_index"]["names"] == ["gripper_open", "gripper_closed"]
    columns = ["episode_index", "phase_index", "action"]
    table = dataset.hf_dataset.select_columns(columns).with_format("numpy")[:]
    episode, phase = np.asarray(table["episode_index"]), np.asarray(table["phase_index"]).reshape(-1)
    closing = np.stack(table["action"])[:, 3] > 0
    np.testing.assert_array_equal(phase, closing.astype(np.int64))
    pick = phase[episode == 0]
    assert pick[0] == 0 and pick[-1] == 1 and np.all(np.diff(pick) >= 0)  # one switch, open to closed
    assert not phase[episode == 1].any()


def test_bad_tasks_are_refused_and_nothing_is_written(tmp_path):
    root = tmp_path / "bad"
    with pytest.raises(ValueError, match="--tasks must be distinct MetaWorld tasks"):
        MetaworldRecordingConfig(("metaworld_reach", "transfer_cube"), root)
    with pytest.raises(ValueError, match="--tasks must be distinct"):
        MetaworldRecordingConfig(("metaworld_reach", "metaworld_reach"), root)
    assert not root.exists() and not root.with_name("bad.partial").exists()
    assert metaworld_tasks()[:2] == ["metaworld_reach", "metaworld_push"]


def test_the_command_records_metaworld_tasks(tmp_path, capsys):
    root = tmp_path / "cli"
    flags = [
        "--tasks=[metaworld_push,metaworld_window_open]",
        f"--dataset.root={root}",
        "--dataset.num_episodes=1",
    ]
    assert main(flags) == 0
    assert "metaworld_push 1/" in capsys.readouterr().out
    dataset = LeRobotDataset("local/cli", root=root)
    assert dataset.num_episodes == 2 and dataset[0]["observation.environment_state"].shape == (35,)


@pytest.mark.parametrize(
    ("flags", "refused"),
    [
        (["--task=transfer_cube", "--tasks=[metaworld_reach]"], "not both or neither"),
        (["--tasks=[metaworld_reach,insertion]"], "--tasks must be MetaWorld tasks"),
        (["--task=insertion", "--task_code=true"], "--task_code goes with MetaWorld tasks only"),
        (["--task=metaworld_reach", "--environment_state=false"], "nothing would show the objects"),
        (
            [
                "--task=metaworld_reach",
                "--environment_state=false",
                "--cameras=[corner2]",
                "--task_code=true",
            ],
            "--task_code=true appends to the environment state",
        ),  # fmt: skip
    ],
    ids=["both", "not-metaworld", "code", "nothing-observed", "code-without-state"],
)
def test_the_command_refuses_bad_task_flags(flags, refused, tmp_path, capsys):
    assert main([*flags, f"--dataset.root={tmp_path / 'd'}"]) == 2
    assert refused in capsys.readouterr().err and not (tmp_path / "d").exists()
