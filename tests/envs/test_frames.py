"""The eval-video frame observed by state-only envs (LeRobot 0.7 takes eval videos from the observation)."""

import gymnasium as gym
import numpy as np
from lerobot.envs.configs import EnvConfig

from lerobot_meat.envs.configs import AlohaFastEnvConfig, FrankaKitchenEnvConfig, register_gym_envs
from lerobot_meat.envs.frames import VIDEO_FRAME
from lerobot_meat.tasks import TASKS, kitchen_instruction


def make(**kwargs):
    register_gym_envs()
    return gym.make("lerobot_meat/AlohaTransferCube-v0", environment_state=True, visualization_height=24,
                    visualization_width=32, **kwargs)  # fmt: skip


def test_a_state_only_env_observes_its_video_frame_only_when_asked():
    plain, framed = make(cameras=()), make(cameras=(), frame_in_observation=True)
    try:
        assert "pixels" not in plain.reset(seed=0)[0]
        observation, _ = framed.reset(seed=0)
        frame = observation["pixels"][VIDEO_FRAME]
        assert frame.shape == (24, 32, 3) and frame.dtype == np.uint8 and frame.std() > 0
        stepped = framed.step(np.zeros(14))[0]
        assert framed.observation_space.contains(stepped)
        np.testing.assert_array_equal(stepped["pixels"][VIDEO_FRAME], framed.unwrapped.render())  # post-step
    finally:
        plain.close()
        framed.close()


def test_an_env_with_a_camera_is_left_as_it_is():
    env = make(cameras=("top",), observation_height=24, observation_width=32, frame_in_observation=True)
    try:
        assert set(env.reset(seed=0)[0]["pixels"]) == {"top"}
    finally:
        env.close()


def test_sim_settings_carry_the_instruction_and_the_frame_flag():
    if not hasattr(EnvConfig, "sim_settings"):  # LeRobot 0.4 makes envs from gym_id and gym_kwargs: no frame
        assert "frame_in_observation" not in AlohaFastEnvConfig(task="AlohaTransferCube-v0").gym_kwargs
        return
    aloha = AlohaFastEnvConfig(task="AlohaTransferCube-v0").sim_settings()["kwargs"]
    assert aloha["instruction"] == TASKS["transfer_cube"].instruction
    assert aloha["gym_kwargs"]["frame_in_observation"] is True
    kitchen = FrankaKitchenEnvConfig(tasks_to_complete=["microwave", "kettle"]).sim_settings()["kwargs"]
    assert kitchen["instruction"] == kitchen_instruction(["microwave", "kettle"])
