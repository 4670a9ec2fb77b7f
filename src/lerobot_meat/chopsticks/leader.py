"""A scripted leader: the Chopsticks demonstrator (`chopsticks.script`) on the follower's live scene.

It has no arm of its own. At each new episode of the follower (`ChopsticksEpisodes.episode` changed) it plans
the demonstration from the scene's state (where the rods lie) and then plays the plan by the follower's
simulation clock rather than the wall clock: when the machine is too slow to simulate in real time and the
follower's physics drops time, the demonstrator slows down with it instead of running ahead of the arm. After
the plan it holds the last row (home, gripper open), through a reset period too.
"""

import numpy as np

from lerobot_meat.chopsticks import live_scenes
from lerobot_meat.chopsticks.script import chopsticks_waypoints, trajectory
from lerobot_meat.robots.lite6.arm import HOME, JOINTS
from lerobot_meat.robots.lite6.backend import ArmBackend
from lerobot_meat.robots.lite6.kinematics import ToolKinematics


class ScriptedChopsticksBackend(ArmBackend):
    """The leader's joints and end-effector read from the demonstrator's plan for the follower's layout.

    Args:
        scene: The live scene's name (`--robot.scene`), looked up in `live_scenes` when first read.
        fps: The rate the plan is sampled at (`--dataset.fps`).
    """

    def __init__(self, scene: str, fps: float):
        self.scene = scene
        self.fps = fps
        self._episodes = None
        self._kinematics: ToolKinematics | None = None
        self._plan: np.ndarray | None = None
        self._planned_for = -1

    def connect(self) -> None:
        """Nothing to connect: the follower's scene is found on the first read."""

    def _row(self) -> np.ndarray:
        if self._episodes is None:
            self._episodes = live_scenes.get(self.scene)
        episodes = self._episodes
        if episodes.episode < 0:  # the follower has not been read yet: stay at home
            return np.array([*HOME, 0.0])
        sim = episodes.sim
        if episodes.episode != self._planned_for:
            if self._kinematics is None:
                self._kinematics = ToolKinematics(sim.mujoco, sim.model)
            waypoints = chopsticks_waypoints(episodes.scene.state())
            self._plan = trajectory(self._kinematics, waypoints, self.fps)
            self._planned_for = episodes.episode
        index = min(int(sim.data.time * self.fps), len(self._plan) - 1)  # the scene's clock starts at 0
        return self._plan[index]

    def read_joints(self) -> np.ndarray:
        return self._row()[: len(JOINTS)].copy()

    def read_end_effector(self) -> float:
        return float(self._row()[len(JOINTS)])

    def disconnect(self) -> None:
        self._episodes = None
