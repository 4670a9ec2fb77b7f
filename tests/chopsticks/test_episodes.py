"""The follower's Chopsticks episode schedule (`lerobot-record`'s episode / reset loops) and the scripted
leader on its live scene, in-process with a fake clock (the simulator is real)."""

import json

import numpy as np
import pytest

from lerobot_meat.chopsticks import live_scenes
from lerobot_meat.chopsticks.episodes import ChopsticksEpisodes
from lerobot_meat.chopsticks.leader import ScriptedChopsticksBackend
from lerobot_meat.chopsticks.scene import ChopsticksLayout, make_sim
from lerobot_meat.robots.lite6.arm import HOME
from lerobot_meat.robots.lite6_follower import Lite6FollowerConfig
from lerobot_meat.teleoperators.lite6_leader import Lite6LeaderConfig


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def rod_centers(scene) -> np.ndarray:
    return scene.state().rod_ends.mean(axis=1)[:, :2]


@pytest.fixture
def episodes(tmp_path):
    sim, scene = make_sim()
    clock = FakeClock()
    log = tmp_path / "trials.jsonl"
    episodes = ChopsticksEpisodes(
        sim, scene, seed=5, episode_time_s=2.0, reset_time_s=1.0, trial_log=log, model="M", clock=clock
    )
    yield episodes, clock, log
    sim.close()


def test_a_new_layout_per_episode_after_the_episode_and_reset_periods(episodes):
    episodes, clock, log = episodes
    assert episodes.tick()  # the first observation places episode 0
    assert episodes.episode == 0 and episodes.phase == "episode"
    assert rod_centers(episodes.scene) == pytest.approx(
        np.asarray(ChopsticksLayout.sample(5).centers), abs=1e-6
    )
    for now in (0.05, 1.0, 1.999):  # the recording loop's observations
        clock.now = now
        assert not episodes.tick()
        episodes.observe()
    clock.now = 2.0  # the reset loop's first observation: the episode ends, its trial is written
    assert not episodes.tick() and episodes.phase == "reset"
    assert [json.loads(line) for line in log.read_text().splitlines()] == [
        {"task": "lite6_chopsticks", "model": "M", "stage": 0, "seed": 0, "efforts": []}
    ]
    clock.now = 2.9
    assert not episodes.tick()
    clock.now = 4.5  # saving took a while: the next observation starts episode 1 on layout seed 6
    assert episodes.tick() and episodes.episode == 1 and episodes.layout_seed == 6
    assert rod_centers(episodes.scene) == pytest.approx(
        np.asarray(ChopsticksLayout.sample(6).centers), abs=1e-6
    )
    assert episodes.sim.joints() == pytest.approx(np.asarray(HOME), abs=1e-9)
    assert episodes.sim.data.time == 0.0  # the scene's clock restarts: the scripted leader plays from it
    episodes.finish()  # disconnect: the last episode has no observation after it
    episodes.finish()  # only once
    assert len(log.read_text().splitlines()) == 2


def test_without_a_reset_period_the_next_episode_starts_at_once(episodes):
    episodes, clock, _ = episodes
    episodes.reset_time_s = 0.0
    episodes.tick()
    clock.now = 2.0
    assert episodes.tick() and episodes.episode == 1 and len(episodes.results) == 1


def test_the_scripted_leader_replans_for_each_episode_on_the_follower_scene(episodes):
    episodes, clock, _ = episodes
    leader = ScriptedChopsticksBackend("chopsticks", fps=20)
    with pytest.raises(RuntimeError, match="--robot.scene=chopsticks"):
        leader.read_joints()  # no follower connected with that scene
    live_scenes.register("chopsticks", episodes)
    try:
        assert leader.read_joints() == pytest.approx(np.asarray(HOME))  # before the first observation
        episodes.tick()
        first = leader._row()
        episodes.sim.data.time = 3.0  # three seconds into the demonstration: over the first rod, going down
        over_rod = leader.read_joints()
        assert np.abs(over_rod - first[:6]).max() > 0.1
        clock.now = 2.0
        episodes.reset_time_s = 0.0
        episodes.tick()  # episode 1: another layout, another plan
        episodes.sim.data.time = 3.0
        assert np.abs(leader.read_joints() - over_rod).max() > 0.01
        assert leader.read_end_effector() in (0.0, 1.0)
    finally:
        live_scenes.unregister("chopsticks", episodes)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"backend": "xarm", "ip": "1.2.3.4", "scene": "chopsticks"}, "robot.backend=mujoco"),
        ({"backend": "mujoco", "scene": "kitchen"}, "robot.scene"),
        ({"backend": "mujoco", "trial_log": "t.jsonl"}, "robot.scene=chopsticks"),
        ({"backend": "mujoco", "scene_state": True}, "robot.scene=chopsticks"),
        ({"backend": "mujoco", "scene": "chopsticks", "episode_time_s": 0}, "robot.episode_time_s"),
        ({"backend": "mujoco", "scene": "chopsticks", "reset_time_s": -1}, "robot.reset_time_s"),
    ],
)
def test_follower_scene_options_are_checked_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Lite6FollowerConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"backend": "mujoco", "script": "stack"}, "teleop.script"),
        ({"backend": "mujoco", "script": "chopsticks"}, "end_effector_input=trajectory"),
    ],
)
def test_leader_script_options_are_checked_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Lite6LeaderConfig(**kwargs)
