"""The aloha_fast env: same frames and success semantics as gym-aloha, through LeRobot's env factory."""

import subprocess
import sys

import gym_aloha  # noqa: F401  (registers gym-aloha's own envs)
import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.factory import make_env

from helpers import env_observation
from lerobot_meat.compat import only_vector_env
from lerobot_meat.envs.configs import AlohaFastEnvConfig, register_gym_envs
from lerobot_meat.tasks import TASKS

register_gym_envs()  # lazy entry points: gym.make imports the simulator module


def test_top_camera_frames_equal_gym_alohas_for_the_same_seed_and_actions():
    reference = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos")
    fast = gym.make("lerobot_meat/AlohaTransferCube-v0")
    ref_obs, _ = reference.reset(seed=5)
    fast_obs, info = fast.reset(seed=5)
    assert fast_obs["pixels"]["top"].shape == (480, 640, 3) and info["reward_stage"] == 0
    np.testing.assert_array_equal(fast_obs["pixels"]["top"], ref_obs["pixels"]["top"])
    rng = np.random.default_rng(0)
    for _ in range(4):
        action = (ref_obs["agent_pos"] + rng.normal(0, 0.05, 14)).astype(np.float32)
        ref_obs, ref_reward, ref_done, _, ref_info = reference.step(action)
        fast_obs, fast_reward, fast_done, _, fast_info = fast.step(action)
        np.testing.assert_array_equal(fast_obs["pixels"]["top"], ref_obs["pixels"]["top"])
        np.testing.assert_array_equal(fast_obs["agent_pos"], ref_obs["agent_pos"])
        assert (fast_reward, fast_done, fast_info["is_success"]) == (
            ref_reward,
            ref_done,
            ref_info["is_success"],
        )
        assert fast_info["reward_stage"] == int(fast_reward)


def test_renders_only_the_requested_cameras_at_the_requested_size():
    env = gym.make("lerobot_meat/AlohaInsertion-v0", cameras=("top", "front_close"), observation_height=24,
                   observation_width=32, environment_state=True, shadows=False)  # fmt: skip
    observation, _ = env.reset(seed=0)
    assert set(observation) == {"pixels", "agent_pos", "environment_state"}
    assert set(observation["pixels"]) == {"top", "front_close"}
    assert observation["pixels"]["top"].shape == (24, 32, 3)
    assert observation["environment_state"].shape == (14,)
    assert env.observation_space.contains(observation)


def test_lerobots_env_factory_makes_it_from_its_config():
    env_cfg = AlohaFastEnvConfig(
        task="AlohaTransferCube-v0", cameras=[], environment_state=True, episode_length=3
    )
    vec = only_vector_env(make_env(env_cfg))
    observation, _ = vec.reset(seed=[0])
    assert env_observation(observation, env_cfg, "environment_state").shape == (1, 7)
    vec.close()


def test_a_missing_simulator_is_one_error_that_names_the_extra():
    code = (
        "import sys; sys.modules['dm_control'] = None\n"
        "try:\n    import lerobot_meat.envs.aloha_fast\n"
        "except ImportError as error:\n    print(error)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "'dm_control'" in result.stdout and 'pip install -e ".[aloha]"' in result.stdout, result.stdout


@pytest.mark.slow
def test_async_forkserver_workers_make_the_env_from_its_config_alone():
    """LeRobot 0.6's lerobot-eval makes envs in forkserver workers, which import nothing beforehand: the
    config (pickled with the env factory) must register its gym id there by itself."""
    cfg = AlohaFastEnvConfig(task="AlohaInsertion-v0", cameras=[], environment_state=True, episode_length=3)

    def make_one():
        return gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)

    vec = gym.vector.AsyncVectorEnv([make_one, make_one], context="forkserver")
    try:
        observation, _ = vec.reset(seed=[0, 1])
        assert observation["environment_state"].shape == (2, 14)
        assert vec.get_attr("task") == ("insertion", "insertion")
        assert vec.get_attr("task_description") == (TASKS["insertion"].instruction,) * 2
        vec.step(observation["agent_pos"])
    finally:
        vec.close()
