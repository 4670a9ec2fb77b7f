"""The Lite 6 follower as a LeRobot `Robot`, driven by `lerobot-teleoperate` and `lerobot-record`.

State and action are the paper's 7-d vectors (`joint1.pos` .. `joint6.pos` in radians, `gripper.pos` 0 open /
1 closed), plus one (H, W, 3) image per camera; the simulated Chopsticks scene can add its rods' positions to
the state (`scene_state`). Every action passes `lite6.safety` before it reaches the arm,
and `send_action` returns what was sent.
"""

import logging
from functools import cached_property

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_meat.robots.lite6 import arm
from lerobot_meat.robots.lite6.backend import ArmBackend
from lerobot_meat.robots.lite6.camera_config import Lite6SimCameraConfig
from lerobot_meat.robots.lite6.safety import SafetyLimits, parse_action, safe_target
from lerobot_meat.robots.lite6_follower.config_lite6_follower import Lite6FollowerConfig

logger = logging.getLogger(__name__)


class TrackingError:
    """The largest gap between the last joint target sent and the joints read next, while connected."""

    def __init__(self):
        self.max_rad = 0.0
        self.samples = 0

    def add(self, target: np.ndarray | None, present: np.ndarray) -> None:
        if target is not None:
            self.max_rad = max(self.max_rad, float(np.abs(target - present).max()))
            self.samples += 1


class Lite6Follower(Robot):
    """A UFactory Lite 6 following joint targets, real (`backend=xarm`) or simulated (`backend=mujoco`)."""

    config_class = Lite6FollowerConfig
    name = "lite6_follower"
    # Every action is a position target (joints and end effector, `*.pos`) that the controller keeps until the
    # next one, so resending the last targets holds the arm: LeRobot 0.7's remote inference needs that hold
    # for the ticks without a fresh action (compat, item 13).
    supports_position_hold = True

    def __init__(self, config: Lite6FollowerConfig, api_factory=None):
        super().__init__(config)
        self.config = config
        self.limits = SafetyLimits.from_config(config.joint_limits, config.max_relative_target)
        self.api_factory = api_factory  # tests pass a stand-in for the SDK object (xarm)
        self.backend: ArmBackend | None = None
        self.sim = None
        self._last_target: np.ndarray | None = None
        self._end_effector_sent: float | None = None
        self.tracking = TrackingError()
        self.episodes = None  # the scene's ChopsticksEpisodes while connected with `scene=chopsticks`
        if config.backend == "mujoco":
            from lerobot_meat.robots.lite6.camera import Lite6SimCamera  # noqa: PLC0415 - MuJoCo on use

            self.cameras = {
                key: Lite6SimCamera(cfg, cfg.camera or key, lambda: self.sim)
                for key, cfg in config.cameras.items()
                if isinstance(cfg, Lite6SimCameraConfig)
            }
        else:
            self.cameras = make_cameras_from_configs(config.cameras)

    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        images = {key: (cfg.height, cfg.width, 3) for key, cfg in self.config.cameras.items()}
        objects = {}
        if self.config.scene_state:
            from lerobot_meat.chopsticks.scene import object_state_keys  # noqa: PLC0415 - the task's room

            objects = dict.fromkeys(object_state_keys(), float)
        return {**arm.features(), **objects, **images}

    @cached_property
    def action_features(self) -> dict[str, type]:
        return arm.features()

    @property
    def is_connected(self) -> bool:
        return self.backend is not None and all(cam.is_connected for cam in self.cameras.values())

    @property
    def is_calibrated(self) -> bool:
        return True  # the Lite 6's joint encoders are absolute and calibrated at the factory

    def calibrate(self) -> None:
        """Nothing to calibrate: the Lite 6 reports joint angles in radians from its absolute encoders."""

    def configure(self) -> None:
        """The backend sets the arm's mode on connect."""

    def _make_backend(self) -> ArmBackend:
        if self.config.backend == "xarm":
            from lerobot_meat.robots.lite6.xarm import XArmBackend  # noqa: PLC0415 - the SDK on use

            return XArmBackend(self.config.ip, "follower", self.config.end_effector, self.api_factory)
        from lerobot_meat.robots.lite6.sim import Lite6Sim, MujocoFollowerBackend  # noqa: PLC0415

        sizes = {cfg.camera or key: (cfg.height, cfg.width) for key, cfg in self.config.cameras.items()}
        if self.config.scene is None:
            self.sim = Lite6Sim(scene=True, image_sizes=sizes)
            return MujocoFollowerBackend(self.sim)
        from lerobot_meat.chopsticks import live_scenes  # noqa: PLC0415
        from lerobot_meat.chopsticks.episodes import ChopsticksEpisodes  # noqa: PLC0415
        from lerobot_meat.chopsticks.scene import make_sim  # noqa: PLC0415

        self.sim, scene = make_sim(image_sizes=sizes)
        cfg = self.config
        self.episodes = ChopsticksEpisodes(
            self.sim,
            scene,
            seed=cfg.scene_seed,
            episode_time_s=cfg.episode_time_s,
            reset_time_s=cfg.reset_time_s,
            trial_log=cfg.trial_log,
            model=cfg.trial_model,
            trial_seed=cfg.trial_seed,
        )
        live_scenes.register(cfg.scene, self.episodes)
        return MujocoFollowerBackend(self.sim)

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        backend = self._make_backend()
        try:
            backend.connect()
        except Exception:
            self._disconnect()  # the scene `_make_backend` registered, so that a retry can connect
            raise
        self.backend = backend
        try:
            for cam in self.cameras.values():
                cam.connect()
        except Exception:
            self._disconnect()
            raise
        self._last_target = None
        self._end_effector_sent = None
        logger.info("%s connected (%s backend)", self, self.config.backend)

    @check_if_not_connected
    def get_observation(self) -> dict:
        self.backend.check_health()
        if self.episodes is not None and self.episodes.tick():
            # A new layout, the arm teleported home: nothing sent before applies, the gripper opens.
            self._last_target = None
            self._end_effector_sent = None
            self.backend.write_end_effector(False)
        joints = self.backend.read_joints()
        scene_state = self.episodes.observe() if self.episodes is not None else None
        self.tracking.add(self._last_target, joints)
        state = arm.ArmState(joints=joints, end_effector=self.backend.read_end_effector())
        observation: dict = state.to_dict()
        if self.config.scene_state:  # the config allows it only with a scene, hence with `episodes`
            observation.update(scene_state.object_values())
        for key, cam in self.cameras.items():
            observation[key] = cam.read_latest()
        return observation

    @check_if_not_connected
    def send_action(self, action: dict) -> dict:
        """Check, clip and send one action; returns the action sent (clipped where the limits applied).

        Raises:
            UnsafeActionError: a key is missing, a value is NaN/inf or outside the arm's limits.
        """
        joints, end_effector = parse_action(action)
        present = self.backend.read_joints()
        target = safe_target(joints, present, self.limits)
        self.backend.write_joints(target)
        self._last_target = target
        closed = end_effector >= 0.5
        if self._end_effector_sent is None or closed != (self._end_effector_sent >= 0.5):
            self.backend.write_end_effector(closed)  # only on change: the tool's IO is not a stream
            self._end_effector_sent = arm.CLOSED if closed else arm.OPEN
        return arm.ArmState(joints=target, end_effector=self._end_effector_sent).to_dict()

    @check_if_not_connected
    def disconnect(self) -> None:
        self._disconnect()

    def _disconnect(self) -> None:
        if self.episodes is not None:
            from lerobot_meat.chopsticks import live_scenes  # noqa: PLC0415

            self.episodes.finish()  # the last episode has no observation after it
            live_scenes.unregister(self.config.scene, self.episodes)
            self.episodes = None
        for cam in self.cameras.values():
            cam.disconnect()
        backend, self.backend = self.backend, None
        if backend is not None:
            backend.disconnect()
        logger.info(
            "%s disconnected; largest tracking error %.4f rad over %d steps",
            self,
            self.tracking.max_rad,
            self.tracking.samples,
        )
        self.sim = None
