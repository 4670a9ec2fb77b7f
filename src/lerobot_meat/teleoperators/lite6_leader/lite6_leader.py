"""The Lite 6 leader as a LeRobot `Teleoperator`: its joints (radians) + the keyboard's end-effector value.

On the real arm (`backend=xarm`) the leader is in joint teach mode and moved by hand; in simulation
(`backend=mujoco`) a second simulated arm plays a trajectory, so `lerobot-teleoperate` and `lerobot-record`
run end to end without hardware.
"""

import logging
from functools import cached_property

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_meat.robots.lite6 import arm
from lerobot_meat.robots.lite6.backend import ArmBackend
from lerobot_meat.teleoperators.lite6_leader.config_lite6_leader import Lite6LeaderConfig
from lerobot_meat.teleoperators.lite6_leader.keyboard import EndEffectorKeys

logger = logging.getLogger(__name__)


def load_trajectory(config: Lite6LeaderConfig) -> np.ndarray:
    """The (T, 7) trajectory the simulated leader plays: the file's, or the scripted motion."""
    if config.trajectory_path is None:
        from lerobot_meat.robots.lite6.sim import scripted_trajectory  # noqa: PLC0415

        return scripted_trajectory(config.trajectory_duration_s, config.trajectory_fps, config.seed)
    trajectory = np.load(config.trajectory_path)
    if trajectory.ndim != 2 or trajectory.shape[1] != len(arm.KEYS) or len(trajectory) == 0:
        raise ValueError(
            f"`teleop.trajectory_path` {config.trajectory_path} holds {trajectory.shape}; expected (T, 7): "
            f"{list(arm.KEYS)}"
        )
    if not np.isfinite(trajectory).all():
        raise ValueError(f"`teleop.trajectory_path` {config.trajectory_path} holds NaN or infinite values")
    return trajectory.astype(np.float64)


class Lite6Leader(Teleoperator):
    """A UFactory Lite 6 leader arm, real or simulated, with the end-effector on the keyboard."""

    config_class = Lite6LeaderConfig
    name = "lite6_leader"

    def __init__(self, config: Lite6LeaderConfig, api_factory=None):
        super().__init__(config)
        self.config = config
        self.api_factory = api_factory  # tests pass a stand-in for the SDK object (xarm)
        self.backend: ArmBackend | None = None
        self.keys = EndEffectorKeys(config.open_key, config.close_key)

    @cached_property
    def action_features(self) -> dict[str, type]:
        return arm.features()

    @cached_property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self.backend is not None

    @property
    def is_calibrated(self) -> bool:
        return True  # absolute, factory-calibrated encoders

    def calibrate(self) -> None:
        """Nothing to calibrate: the Lite 6 reports joint angles in radians."""

    def configure(self) -> None:
        """The backend sets teach mode on connect."""

    def _make_backend(self) -> ArmBackend:
        if self.config.backend == "xarm":
            from lerobot_meat.robots.lite6.xarm import XArmBackend  # noqa: PLC0415 - the SDK on use

            return XArmBackend(self.config.ip, "leader", api_factory=self.api_factory)
        if self.config.script is not None:
            from lerobot_meat.chopsticks.leader import (  # noqa: PLC0415 - MuJoCo on use
                ScriptedChopsticksBackend,
            )

            return ScriptedChopsticksBackend(self.config.script, self.config.trajectory_fps)
        from lerobot_meat.robots.lite6.sim import Lite6Sim, MujocoLeaderBackend  # noqa: PLC0415

        trajectory = load_trajectory(self.config)
        return MujocoLeaderBackend(Lite6Sim(scene=False), trajectory, self.config.trajectory_fps)

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        if self.config.end_effector_input == "keyboard":
            self.keys.start_listener()  # fails first, before an arm changes mode, when there is no display
        backend = self._make_backend()
        try:
            backend.connect()
        except Exception:
            self.keys.stop()
            raise
        self.backend = backend
        logger.info("%s connected (%s backend)", self, self.config.backend)

    @check_if_not_connected
    def get_action(self) -> dict[str, float]:
        joints = self.backend.read_joints()
        if self.config.end_effector_input == "keyboard":
            end_effector = self.keys.value
        else:
            end_effector = self.backend.read_end_effector()
        return arm.ArmState(joints=joints, end_effector=end_effector).to_dict()

    def send_feedback(self, feedback: dict) -> None:
        """The Lite 6 leader takes no feedback."""

    @check_if_not_connected
    def disconnect(self) -> None:
        self.keys.stop()
        backend, self.backend = self.backend, None
        backend.disconnect()
