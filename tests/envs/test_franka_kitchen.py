"""The franka_kitchen env: LeRobot's observation keys, subtask flags and success, the subtask log, and a MEAT
checkpoint evaluated through `lerobot-eval` with p1..p4."""

import json
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES

from helpers import TINY_POLICY_FLAGS
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.envs.configs import FrankaKitchenEnvConfig
from lerobot_meat.envs.franka_kitchen import FrankaKitchenEnv
from lerobot_meat.tasks import KITCHEN_COMPLETE_TASKS, KITCHEN_PARTIAL_TASKS, kitchen_instruction

BIN = sys.executable.rsplit("/", 1)[0]


def set_goal_state(env: FrankaKitchenEnv, tasks) -> None:
    """Put the objects of `tasks` at their goal joint positions."""
    for task in tasks:
        env.data.qpos[OBS_ELEMENT_INDICES[task]] = OBS_ELEMENT_GOALS[task]
    mujoco.mj_forward(env.model, env.data)


def test_observations_are_lerobots_keys_and_cameras_only_when_asked():
    env = FrankaKitchenEnv()
    observation, info = env.reset(seed=0)
    assert set(observation) == {"agent_pos", "environment_state"}
    assert observation["agent_pos"].shape == (9,) and observation["environment_state"].shape == (21,)
    assert info["subtask_success"].tolist() == [False] * 4 and not info["is_success"]
    env.close()
    env = FrankaKitchenEnv(cameras=("overview",), observation_height=24, observation_width=32)
    observation, _ = env.reset(seed=0)
    assert observation["pixels"]["overview"].shape == (24, 32, 3)
    assert observation["pixels"]["overview"].std() > 0  # a rendered scene, not a blank buffer
    assert env.observation_space.contains(observation)
    env.close()


def test_the_default_subtasks_are_d4rls_complete_set():
    assert KITCHEN_COMPLETE_TASKS == ("microwave", "kettle", "light switch", "slide cabinet")
    assert KITCHEN_PARTIAL_TASKS == ("microwave", "kettle", "bottom burner", "light switch")
    assert FrankaKitchenEnvConfig().tasks_to_complete == list(KITCHEN_COMPLETE_TASKS)
    env = FrankaKitchenEnv()
    assert env.tasks == KITCHEN_COMPLETE_TASKS
    assert env.task_description == kitchen_instruction(KITCHEN_COMPLETE_TASKS)
    env.close()
    env = FrankaKitchenEnv(tasks_to_complete=KITCHEN_PARTIAL_TASKS)
    assert env.task_description == kitchen_instruction(KITCHEN_PARTIAL_TASKS)
    assert "bottom burner" in env.task_description and "bottom burner" not in kitchen_instruction(
        KITCHEN_COMPLETE_TASKS
    )
    env.close()


def test_flags_follow_the_tasks_order_and_success_needs_all_of_them():
    env = FrankaKitchenEnv()
    env.reset(seed=0)
    set_goal_state(env, ["kettle"])
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert info["subtask_success"].tolist() == [False, True, False, False]
    assert reward == 1 and not terminated and not info["is_success"]
    # The partial set's extra subtask (bottom burner) is not one of the complete set's.
    set_goal_state(env, KITCHEN_PARTIAL_TASKS)
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert info["subtask_success"].tolist() == [True, True, True, False]
    assert reward == 3 and not terminated and not info["is_success"]
    set_goal_state(env, KITCHEN_COMPLETE_TASKS)
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert info["subtask_success"].tolist() == [True] * 4
    assert reward == 4 and terminated and info["is_success"]
    env.close()


def test_the_partial_set_succeeds_on_its_own_goals():
    env = FrankaKitchenEnv(tasks_to_complete=KITCHEN_PARTIAL_TASKS)
    env.reset(seed=0)
    set_goal_state(env, ["slide cabinet"])
    _, reward, _, _, info = env.step(np.zeros(9))
    assert reward == 0 and info["subtask_success"].tolist() == [False] * 4
    set_goal_state(env, KITCHEN_PARTIAL_TASKS)
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert reward == 4 and terminated and info["is_success"]
    env.close()


def test_a_seeded_episode_appends_its_flags_to_the_subtask_log(tmp_path):
    log = tmp_path / "subtasks.jsonl"
    env = FrankaKitchenEnv(tasks_to_complete=("light switch", "microwave"), episode_length=3, subtask_log=log)
    env.reset(seed=7)
    set_goal_state(env, ["microwave"])
    for _ in range(3):
        env.step(np.zeros(9))
    env.reset()  # an automatic reset (no seed) is not logged
    for _ in range(3):
        env.step(np.zeros(9))
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert records == [{"seed": 7, "steps": 3, "tasks": ["light switch", "microwave"],
                        "completed": [False, True], "completion_order": ["microwave"]}]  # fmt: skip
    env.close()


def test_config_refuses_unknown_subtasks_and_cameras():
    with pytest.raises(ValueError, match="env.tasks_to_complete"):
        FrankaKitchenEnvConfig(tasks_to_complete=["microwave", "dishwasher"])
    with pytest.raises(ValueError, match="env.cameras"):
        FrankaKitchenEnvConfig(cameras=["top"])
    config = FrankaKitchenEnvConfig(cameras=["overview"], observation_height=24, observation_width=32)
    assert config.features["pixels/overview"].shape == (24, 32, 3)
    assert config.features_map["environment_state"] == "observation.environment_state"


@pytest.mark.slow
def test_lerobot_eval_evaluates_a_meat_checkpoint_with_p1_to_p4(tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}

    def run(*cmd: str) -> str:
        result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{(result.stdout + result.stderr)[-4000:]}"
        return result.stdout + result.stderr

    data = tmp_path / "kitchen"
    run(f"{BIN}/lerobot-meat-scripted", "--task=franka_kitchen", f"--dataset.root={data}",
        "--dataset.num_episodes=1", "--episode_length=40")  # fmt: skip
    train = tmp_path / "train"
    run(f"{BIN}/lerobot-train", "--policy.type=meat", *TINY_POLICY_FLAGS, "--dataset.repo_id=local/kitchen",
        f"--dataset.root={data}", f"--output_dir={train}", "--steps=2", "--save_freq=2", "--batch_size=2",
        "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false",
        *tracking_off_flags())  # fmt: skip
    checkpoint = train / "checkpoints" / "000002" / "pretrained_model"
    log = tmp_path / "subtasks.jsonl"
    run(f"{BIN}/lerobot-eval", f"--policy.path={checkpoint}", "--env.type=franka_kitchen",
        "--env.episode_length=6", f"--env.subtask_log={log}", "--env.visualization_height=48",
        "--env.visualization_width=64", "--eval.n_episodes=2", "--eval.batch_size=1", "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}")  # fmt: skip
    info_path = tmp_path / "eval" / "eval_info.json"
    assert len(json.loads(info_path.read_text())["per_task"][0]["metrics"]["max_rewards"]) == 2
    table = run(f"{BIN}/lerobot-meat-stages", f"--eval_info=[{info_path}]", "--task=franka_kitchen",
                f"--subtask_log={log}")  # fmt: skip
    assert "| model | p1 | p2 | p3 | p4 |" in table
    assert "| microwave | kettle | light switch | slide cabinet |" in table
    assert "over 2 episodes" in table
