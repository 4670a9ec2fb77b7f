"""The light env configs: defaults from the task registry, field-named errors, LeRobot's feature mapping and
lazy gym registration (no simulator is imported here)."""

import dataclasses
import subprocess
import sys

import gymnasium as gym
import pytest

from lerobot_meat.envs import configs
from lerobot_meat.envs.configs import AlohaFastEnvConfig, register_gym_envs
from lerobot_meat.tasks import TASKS


def test_rate_and_episode_length_come_from_the_task():
    cube = AlohaFastEnvConfig()
    assert (cube.task, cube.fps, cube.episode_length) == ("AlohaTransferCube-v0", 50, 400)
    insertion = AlohaFastEnvConfig(task="AlohaInsertion-v0", episode_length=30)
    assert (insertion.fps, insertion.episode_length) == (TASKS["insertion"].fps, 30)


def test_env_config_maps_features_like_lerobots_aloha():
    cfg = AlohaFastEnvConfig(task="AlohaTransferCube-v0", cameras=["top", "angle"], environment_state=True)
    assert cfg.type == "aloha_fast" and cfg.gym_id == "lerobot_meat/AlohaTransferCube-v0"
    assert cfg.features_map["pixels/top"] == "observation.images.top"
    assert cfg.features_map["agent_pos"] == "observation.state"
    assert cfg.features_map["environment_state"] == "observation.environment_state"
    assert cfg.features["pixels/angle"].shape == (480, 640, 3)
    assert cfg.features["environment_state"].shape == (TASKS["transfer_cube"].env_state_size,)
    assert cfg.observation.cameras == ["top", "angle"] and cfg.observation.environment_state


@pytest.mark.parametrize(
    "overrides, field_name",
    [({"task": "AlohaStack-v0"}, "env.task"), ({"cameras": ["wrist"]}, "env.cameras"),
     ({"cameras": []}, "env.cameras"), ({"observation_height": 0}, "env.observation_height"),
     ({"fps": 30}, "env.fps"), ({"episode_length": 0}, "env.episode_length")],
)  # fmt: skip
def test_bad_env_config_is_rejected(overrides, field_name):
    with pytest.raises(ValueError, match=field_name):
        AlohaFastEnvConfig(**overrides)


def test_registration_is_lazy_and_skips_tasks_of_other_env_types(monkeypatch):
    other = dataclasses.replace(TASKS["insertion"], name="other", env_type="robosuite", gym_id="Other-v0")
    monkeypatch.setitem(configs.TASKS, "other", other)
    register_gym_envs()
    for spec in TASKS.values():
        if spec.env_type == "aloha_fast":
            entry = gym.registry[f"lerobot_meat/{spec.gym_id}"]
            assert entry.entry_point == configs.GYM_ENTRY_POINT  # strings: the simulator is imported on make
            assert entry.kwargs == {"simulator": configs.ENTRY_POINTS["aloha_fast"], "task": spec.name}
    assert "lerobot_meat/Other-v0" not in gym.registry  # no simulator for that env type here


def test_importing_the_namespace_registers_the_ids_where_gymnasium_is_loaded():
    """LeRobot 0.7's env workers import a gym id's namespace (`lerobot_meat`) to register it. (That importing
    the plugin loads no gymnasium of its own is tests/test_layering.py's.)"""
    code = "import gymnasium, lerobot_meat\nprint('lerobot_meat/AlohaTransferCube-v0' in gymnasium.registry)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split()[-1] == "True", result.stdout + result.stderr
