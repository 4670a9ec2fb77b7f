"""The robomimic env: the paper's defaults, upright frames, agent_pos as the converter writes it, success
from the task's own check, through LeRobot's env factory."""

import gc
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.factory import make_env

from helpers import env_observation
from lerobot_meat.compat import only_vector_env
from lerobot_meat.envs.configs import RobomimicEnvConfig
from lerobot_meat.tasks import TASKS, task_for_gym_id

SIZE = 32


def make(task: str, **overrides) -> gym.Env:
    cfg = RobomimicEnvConfig(task=task, observation_height=SIZE, observation_width=SIZE,
                             visualization_height=SIZE, visualization_width=SIZE, **overrides)  # fmt: skip
    return gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)


def test_defaults_are_the_papers_without_rendering():
    tool_hang, transport = RobomimicEnvConfig(), RobomimicEnvConfig(task="TwoArmTransport")
    assert (tool_hang.task, tool_hang.cameras, tool_hang.fps) == ("ToolHang", ["agentview"], 20)
    assert (tool_hang.episode_length, transport.episode_length) == (700, 600)  # the paper's Table 9
    assert tool_hang.features["pixels/agentview"].shape == (480, 640, 3)
    assert tool_hang.features["agent_pos"].shape == (9,) and tool_hang.features["action"].shape == (7,)
    assert transport.features["agent_pos"].shape == (18,) and transport.features["action"].shape == (14,)
    assert tool_hang.features_map["pixels/agentview"] == "observation.images.agentview"
    assert RobomimicEnvConfig(environment_state=True).features["environment_state"].shape == (44,)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"task": "AlohaInsertion-v0"}, r"`env.task` must be one of \['ToolHang', 'TwoArmTransport'"),
        (
            {"cameras": ["shouldercamera0"]},
            r"`env.cameras` entries must be in .*unknown: \['shouldercamera0'\]",
        ),
        ({"fps": 50}, r"`env.fps` of ToolHang is 20"),
        ({"visualization_camera": "top"}, r"`env.visualization_camera` must be in"),
        ({"cameras": []}, r"`env.cameras` is empty and `env.environment_state` is false"),
    ],
)
def test_bad_settings_name_the_field(overrides, message):
    with pytest.raises(ValueError, match=message):
        RobomimicEnvConfig(**overrides)


@pytest.mark.parametrize("task", ["ToolHang", "TwoArmTransport"])
def test_an_episode_has_upright_frames_the_converters_state_and_no_success(task):
    spec = task_for_gym_id(task)
    env = make(task, cameras=["agentview"], environment_state=True, episode_length=3)
    try:
        observation, info = env.reset(seed=0)
        assert env.observation_space.contains(observation) and info == {"is_success": False}
        suite = env.unwrapped._env
        raw = suite.sim.render(camera_name="agentview", height=SIZE, width=SIZE)
        # robosuite renders upside down (OpenGL's convention); the observation is the frame flipped upright.
        np.testing.assert_array_equal(observation["pixels"]["agentview"], raw[::-1])
        expected = np.concatenate([suite._get_observations(force_update=True)[f"robot{arm}_{key}"]
                                   for arm in range(spec.action_size // 7)
                                   for key in ("eef_pos", "eef_quat", "gripper_qpos")])  # fmt: skip
        np.testing.assert_allclose(observation["agent_pos"], expected, atol=1e-9)
        assert observation["environment_state"].shape == (spec.env_state_size,)
        for step in range(3):
            observation, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0.2)
            assert (reward, terminated, info["is_success"]) == (0.0, False, False)
            assert truncated == (step == 2)  # the episode length
        assert env.render().shape == (SIZE, SIZE, 3)
    finally:
        env.close()


def test_frames_stay_intact_when_the_garbage_collector_frees_an_earlier_scene():
    # A reset replaces robosuite's simulation; had the old one's GL context been left to the garbage
    # collector, collecting it would delete the GL objects of the context current then (another env's, or
    # this env's new one), and that context's later frames would come out garbled.
    envs = [make("Lift", cameras=["agentview"], episode_length=3) for _ in range(2)]
    try:
        for _ in range(3):
            frames = [env.reset(seed=seed)[0]["pixels"]["agentview"] for seed, env in enumerate(envs)]
            gc.collect()
            for env, frame in zip(envs, frames, strict=True):
                np.testing.assert_array_equal(env.render(), frame)
    finally:
        for env in envs:
            env.close()


def test_success_is_the_tasks_own_check_and_ends_the_episode(monkeypatch):
    env = make("Lift", cameras=[], environment_state=True)
    try:
        env.reset(seed=1)
        suite = env.unwrapped._env
        # The real check first (a random action does not lift the cube), then the check itself made true, to
        # show that `is_success` and termination follow it.
        assert env.step(np.zeros(7))[4]["is_success"] is False
        monkeypatch.setattr(suite, "_check_success", lambda: True)
        _, _, terminated, _, info = env.step(np.zeros(7))
        assert terminated and info["is_success"] is True
    finally:
        env.close()


def test_lerobots_env_factory_makes_it_from_its_config():
    env_cfg = RobomimicEnvConfig(task="Lift", cameras=[], environment_state=True, episode_length=2)
    vec = only_vector_env(make_env(env_cfg))
    try:
        observation, _ = vec.reset(seed=[0])
        lift = TASKS["lift"]
        assert env_observation(observation, env_cfg, "agent_pos").shape == (1, lift.state_size)
        assert env_observation(observation, env_cfg, "environment_state").shape == (1, lift.env_state_size)
        assert vec.call("task_description") == (TASKS["lift"].instruction,)
    finally:
        vec.close()


def test_a_missing_simulator_is_one_error_that_names_the_extra():
    code = (
        "import sys; sys.modules['robosuite'] = None\n"
        "try:\n    import lerobot_meat.envs.robomimic\n"
        "except ImportError as error:\n    print(error)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "'robosuite'" in result.stdout and 'pip install -e ".[robomimic]"' in result.stdout, result.stdout


def test_robosuites_import_notices_are_silenced():
    result = subprocess.run([sys.executable, "-c", "import lerobot_meat.envs.robomimic"], capture_output=True,
                            text=True, check=True)  # fmt: skip
    assert "macro" not in result.stderr and "robosuite_models" not in result.stderr, result.stderr
