"""The simulated follower's `scene_state`: the Chopsticks rods' positions in its observation, in-process (the
simulator is real)."""

import numpy as np
import pytest

from lerobot_meat.chopsticks.scene import ChopsticksLayout, object_state_keys
from lerobot_meat.robots.lite6.arm import KEYS
from lerobot_meat.robots.lite6_follower import Lite6FollowerConfig
from lerobot_meat.robots.lite6_follower.lite6_follower import Lite6Follower


def test_the_follower_observes_the_rods_end_points_after_the_arm():
    config = Lite6FollowerConfig(backend="mujoco", scene="chopsticks", scene_seed=3, scene_state=True)
    follower = Lite6Follower(config)
    keys = list(follower.observation_features)
    assert keys[:7] == list(KEYS) and len(keys) == 19
    assert keys[7:10] == ["rod_1.end0_x.pos", "rod_1.end0_y.pos", "rod_1.end0_z.pos"]
    assert keys[-1] == "rod_2.end1_z.pos"
    follower.connect()
    try:
        observation = follower.get_observation()  # the first observation places layout 3
        assert list(observation) == keys and all(isinstance(v, float) for v in observation.values())
        rod_ends = follower.episodes.scene.state().rod_ends  # (rod, end, xyz)
        assert observation["rod_1.end1_x.pos"] == pytest.approx(rod_ends[0, 1, 0])
        assert observation["rod_2.end0_y.pos"] == pytest.approx(rod_ends[1, 0, 1])
        ends = np.asarray([observation[key] for key in object_state_keys()]).reshape(2, 2, 3)
        centers = ends.mean(axis=1)[:, :2]
        assert centers == pytest.approx(np.asarray(ChopsticksLayout.sample(3).centers), abs=1e-6)
    finally:
        follower.disconnect()


def test_without_scene_state_the_observation_is_the_arm_only():
    follower = Lite6Follower(Lite6FollowerConfig(backend="mujoco", scene="chopsticks"))
    assert list(follower.observation_features) == list(KEYS)
