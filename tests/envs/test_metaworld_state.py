"""The mw_state env: MetaWorld's task as LeRobot's metaworld env sets it up, LeRobot's observation keys, the
task code, success as the reward stage, and a MEAT checkpoint trained on scripted demonstrations of two tasks
evaluated through `lerobot-train` and `lerobot-eval`."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from helpers import TINY_POLICY_FLAGS, eval_step_cap_flags
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.envs.configs import MetaworldStateEnvConfig
from lerobot_meat.envs.metaworld_state import MetaworldStateEnv, expert_policy, make_metaworld_env
from lerobot_meat.tasks import METAWORLD_TASKS, TASKS, metaworld_task_code

BIN = sys.executable.rsplit("/", 1)[0]


def test_the_registry_holds_mt10_in_order_with_lerobots_task_names():
    specs = [spec for spec in TASKS.values() if spec.env_type == "mw_state"]
    assert [spec.gym_id for spec in specs] == [f"metaworld-{name}" for name in METAWORLD_TASKS]
    assert len(specs) == 10 and specs[2].name == "metaworld_pick_place"
    assert metaworld_task_code("metaworld-pick-place-v3") == (0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="MetaWorld task must be one of"):
        metaworld_task_code("metaworld-basketball-v3")


def test_observations_are_lerobots_keys_with_the_state_metaworld_observes():
    env = MetaworldStateEnv("metaworld_push")
    observation, info = env.reset(seed=3)
    assert set(observation) == {"agent_pos", "environment_state"} and not info["is_success"]
    raw = env.metaworld_observation
    assert raw.shape == (39,)
    np.testing.assert_array_equal(observation["agent_pos"], raw[:4])
    np.testing.assert_array_equal(observation["environment_state"], raw[4:])
    assert env.observation_space.contains(observation)
    # a seeded reset draws the layout: the same seed gives the same goal, another seed another one
    goal = raw[-3:].copy()
    env.reset(seed=3)
    np.testing.assert_array_equal(env.metaworld_observation[-3:], goal)
    env.reset(seed=4)
    assert not np.allclose(env.metaworld_observation[-3:], goal)
    env.close()


def test_the_task_code_follows_the_state():
    env = MetaworldStateEnv("metaworld_drawer_open", task_code=True)
    observation, _ = env.reset(seed=0)
    assert observation["environment_state"].shape == (45,)
    assert observation["environment_state"][35:].tolist() == list(
        metaworld_task_code("metaworld-drawer-open-v3")
    )
    env.close()


def test_the_expert_succeeds_and_success_is_the_reward_stage():
    env = MetaworldStateEnv("metaworld_reach")
    env.reset(seed=1)
    policy = expert_policy(env.env_name)
    rewards, successes = [], []
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(policy.get_action(env.metaworld_observation))
        rewards.append(reward)
        successes.append(info["is_success"])
        if terminated or truncated:
            break
    assert terminated and successes[-1] and rewards[-1] == 1.0
    assert set(rewards[:-1]) == {0.0} and "shaped_reward" in info
    env.close()


def test_the_corner2_camera_renders_only_when_asked():
    env = MetaworldStateEnv(
        "metaworld_push", cameras=("corner2",), observation_height=32, observation_width=32
    )
    observation, _ = env.reset(seed=0)
    frame = observation["pixels"]["corner2"]
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    with pytest.raises(ValueError, match="cameras must be empty or"):
        MetaworldStateEnv("metaworld_push", cameras=("top",))


def test_the_config_builds_features_and_the_gym_env():
    config = MetaworldStateEnvConfig(task="metaworld-window-close-v3", task_code=True)
    assert config.features["environment_state"].shape == (45,)
    assert config.features["agent_pos"].shape == (4,) and config.features["action"].shape == (4,)
    assert config.fps == 80 and config.episode_length == 400
    env = gym.make(config.gym_id, **config.gym_kwargs)
    observation, _ = env.reset(seed=0)
    assert observation["environment_state"][-10:].argmax() == METAWORLD_TASKS.index("window-close-v3")
    env.close()
    with pytest.raises(ValueError, match="env.task` must be one of"):
        MetaworldStateEnvConfig(task="metaworld-push-v2")
    with pytest.raises(ValueError, match="env.task_code"):
        MetaworldStateEnvConfig(task_code=True, environment_state=False)


def test_a_seed_fixes_the_layout_which_metaworlds_own_reset_does_not():
    """MetaWorld's `reset(seed)` ignores the seed (LeRobot's env then draws layouts from NumPy's global
    generator); this env's seeded reset fixes the layout, in any instance."""
    theirs = make_metaworld_env("push-v3")
    theirs.seeded_rand_vec = False  # MetaWorld's default, which LeRobot's env keeps
    first, _ = theirs.reset(seed=11)
    second, _ = theirs.reset(seed=11)
    assert not np.allclose(first[-3:], second[-3:])
    ours, again = (MetaworldStateEnv("metaworld_push") for _ in range(2))
    first, _ = ours.reset(seed=11)
    ours.reset(seed=12)
    second, _ = again.reset(seed=11)
    np.testing.assert_array_equal(first["environment_state"], second["environment_state"])
    for env in (ours, again, theirs):
        env.close()


def command_runner(cwd):
    """A function that runs one command in `cwd` (offline, EGL rendering) and asserts that it succeeds."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}

    def run(*cmd: str) -> str:
        result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
        assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{(result.stdout + result.stderr)[-4000:]}"
        return result.stdout + result.stderr

    return run


@pytest.mark.slow
def test_lerobot_trains_on_two_tasks_and_evaluates_each(tmp_path):
    run = command_runner(tmp_path)

    data = tmp_path / "metaworld"
    run(f"{BIN}/lerobot-meat-scripted", "--tasks=[metaworld_reach,metaworld_push]", "--task_code=true",
        f"--dataset.root={data}", "--dataset.num_episodes=1")  # fmt: skip
    train = tmp_path / "train"
    run(f"{BIN}/lerobot-train", "--policy.type=meat", *TINY_POLICY_FLAGS, "--dataset.repo_id=local/metaworld",
        f"--dataset.root={data}", f"--output_dir={train}", "--steps=2", "--save_freq=2", "--batch_size=2",
        "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false",
        *tracking_off_flags())  # fmt: skip
    checkpoint = train / "checkpoints" / "000002" / "pretrained_model"
    for task in ("metaworld-reach-v3", "metaworld-push-v3"):
        out = tmp_path / "eval" / task
        run(f"{BIN}/lerobot-eval", f"--policy.path={checkpoint}", "--env.type=mw_state", f"--env.task={task}",
            "--env.task_code=true", "--env.episode_length=8", "--env.visualization_height=32",
            "--env.visualization_width=32", "--eval.n_episodes=2", "--eval.batch_size=2",
            "--policy.device=cpu", f"--output_dir={out}")  # fmt: skip
        metrics = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
        assert len(metrics["max_rewards"]) == 2 and set(metrics["max_rewards"]) <= {0.0, 1.0}


@pytest.mark.slow
@pytest.mark.latest_line  # 0.4's env runs MetaWorld's 500 steps, two renders each
def test_a_checkpoint_trained_on_the_corner2_image_runs_in_lerobots_own_metaworld_env(tmp_path):
    """Recorded with LeRobot's metaworld observation (the 480x480 corner2 image and the 4-d state, no
    environment state), a checkpoint is evaluated by `lerobot-eval --env.type=metaworld`, LeRobot's env and
    MetaWorld's renderer, with LeRobot's `--rename_map` from its image key to the camera's."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env

    from lerobot_meat.compat import only_vector_env

    run = command_runner(tmp_path)
    data, repo_id = tmp_path / "reach_image", "local/reach_image"
    run(f"{BIN}/lerobot-meat-scripted", "--task=metaworld_reach", "--cameras=[corner2]", "--image_height=480",
        "--image_width=480", "--environment_state=false", f"--dataset.root={data}",
        "--dataset.num_episodes=1", f"--dataset.repo_id={repo_id}")  # fmt: skip
    features = LeRobotDatasetMetadata(repo_id, root=data).features
    lerobots = only_vector_env(make_env(EnvConfig.get_choice_class("metaworld")(task="metaworld-reach-v3")))
    try:  # what LeRobot's env observes: one image (observation.image) and the state; 0.4 names them raw
        spaces = lerobots.single_observation_space.spaces  # the dict of them (a Dict's `in` tests samples)
        image = spaces["pixels"] if "pixels" in spaces else spaces["observation.image"]
        state = spaces["agent_pos"] if "agent_pos" in spaces else spaces["observation.state"]
        assert len(spaces) == 2
        assert tuple(features["observation.images.corner2"]["shape"]) == image.shape
        assert tuple(features["observation.state"]["shape"]) == state.shape
    finally:
        lerobots.close()
    assert "observation.environment_state" not in features
    train = tmp_path / "train"
    run(f"{BIN}/lerobot-train", "--policy.type=meat", *TINY_POLICY_FLAGS, f"--dataset.repo_id={repo_id}",
        f"--dataset.root={data}", f"--output_dir={train}", "--steps=2", "--save_freq=2", "--batch_size=2",
        "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false",
        *tracking_off_flags())  # fmt: skip
    checkpoint = train / "checkpoints" / "000002" / "pretrained_model"
    out = tmp_path / "eval"
    # One episode, each frame through MetaWorld's renderer twice (observation, video): 0.7 caps it at 40
    # steps, 0.4's LeRobot env runs MetaWorld's 500.
    run(f"{BIN}/lerobot-eval", f"--policy.path={checkpoint}", "--env.type=metaworld",
        "--env.task=metaworld-reach-v3", '--rename_map={"observation.image": "observation.images.corner2"}',
        "--eval.n_episodes=1", "--eval.batch_size=1", *eval_step_cap_flags(40), "--policy.device=cpu",
        f"--output_dir={out}")  # fmt: skip
    metrics = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
    assert len(metrics["max_rewards"]) == 1
