"""Config of the Lite 6 follower, registered as `lite6_follower` (light: no SDK, no simulator)."""

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_meat.robots.lite6.arm import END_EFFECTOR_KINDS
from lerobot_meat.robots.lite6.backend import check_backend
from lerobot_meat.robots.lite6.camera_config import Lite6SimCameraConfig
from lerobot_meat.robots.lite6.safety import SafetyLimits

# The simulated scenes a follower can be in (the task rooms: `lerobot_meat.chopsticks`).
SCENES = ("chopsticks",)


@RobotConfig.register_subclass("lite6_follower")
@dataclass
class Lite6FollowerConfig(RobotConfig):
    """A UFactory Lite 6 following joint targets: 6 joints in radians + the end-effector (0 open, 1 closed).

    Args:
        backend: "xarm" (the real arm, needs `ip`) or "mujoco" (the simulated arm on a table).
        ip: The controller's IP address (xarm).
        end_effector: "gripper" (the Lite 6 gripper) or "vacuum" (the vacuum gripper); the simulation has the
            gripper only.
        max_relative_target: The most a joint target may move from the present position per control step,
            in radians (one value or 6); None: no cap. Targets further away are clipped, as LeRobot's
            followers do.
        joint_limits: 6 [lower, upper] workspace limits in radians within the arm's own; targets are clipped
            into them. None: the arm's limits. Targets outside the arm's limits are refused.
        cameras: LeRobot cameras (`opencv`, `intelrealsense`, ... on the real arm; `lite6_sim` "side" and
            "front" on the simulated one).
        scene: mujoco only: None (the bare table) or "chopsticks" (two rods and a cup, a new layout per
            episode, Table 4's stages detected; see `lerobot_meat.chopsticks.episodes`).
        scene_seed: The first episode's layout seed; episode k gets `scene_seed + k`.
        episode_time_s: With a scene: the same value as `--dataset.episode_time_s` (the follower keeps
            `lerobot-record`'s episode schedule from it); None: one layout while connected.
        reset_time_s: With a scene: the same value as `--dataset.reset_time_s`.
        trial_log: With a scene: append one trial per episode (stage, efforts) to this JSONL log, the format
            of `lerobot-meat-trials`.
        trial_model / trial_seed: The trials' model name and (training) seed.
        scene_state: With a scene: also observe the rods' axis end points (world frame, metres) as 12 float
            features, `rod_1.end0_x.pos` .. `rod_2.end1_z.pos`, which LeRobot puts into
            `observation.state` after the arm's 7. Simulation only: it tells a policy where the rods are,
            which on the real arm only the cameras can.
    """

    backend: str = "xarm"
    ip: str | None = None
    end_effector: str = "gripper"
    max_relative_target: float | list[float] | None = 0.1
    joint_limits: list[list[float]] | None = None
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    scene: str | None = None
    scene_seed: int = 0
    episode_time_s: float | None = None
    reset_time_s: float = 0.0
    trial_log: Path | None = None
    trial_model: str = "MEAT"
    trial_seed: int = 0
    scene_state: bool = False

    def __post_init__(self):
        super().__post_init__()
        check_backend(self.backend, "robot.backend")
        if self.end_effector not in END_EFFECTOR_KINDS:
            raise ValueError(
                f"`robot.end_effector` must be one of {list(END_EFFECTOR_KINDS)}, got {self.end_effector!r}"
            )
        if self.backend == "xarm" and not self.ip:
            raise ValueError("`robot.ip` is required with `robot.backend=xarm` (the Lite 6 controller's IP)")
        sim_cameras = {k for k, c in self.cameras.items() if isinstance(c, Lite6SimCameraConfig)}
        if self.backend == "mujoco":
            if sim_cameras != set(self.cameras):
                raise ValueError(
                    "`robot.backend=mujoco` renders its scene's cameras: every entry of `robot.cameras` must "
                    f"be `type: lite6_sim`; {sorted(set(self.cameras) - sim_cameras)} are not"
                )
            if self.end_effector != "gripper":
                raise ValueError(
                    "the simulated Lite 6 has the gripper only: use `robot.end_effector=gripper`"
                )
        elif sim_cameras:
            raise ValueError(f"`lite6_sim` cameras {sorted(sim_cameras)} need `robot.backend=mujoco`")
        SafetyLimits.from_config(self.joint_limits, self.max_relative_target)  # refuses bad values now
        self._check_scene()

    def _check_scene(self) -> None:
        if self.scene is None:
            if self.trial_log is not None or self.episode_time_s is not None or self.scene_state:
                raise ValueError(
                    "`robot.trial_log`, `robot.episode_time_s` and `robot.scene_state` need "
                    "`robot.scene=chopsticks`"
                )
            return
        if self.scene not in SCENES:
            raise ValueError(f"`robot.scene` must be one of {list(SCENES)} or None, got {self.scene!r}")
        if self.backend != "mujoco":
            raise ValueError(f"`robot.scene={self.scene}` is simulated: it needs `robot.backend=mujoco`")
        if self.episode_time_s is not None and self.episode_time_s <= 0:
            raise ValueError(f"`robot.episode_time_s` must be positive, got {self.episode_time_s}")
        if self.reset_time_s < 0:
            raise ValueError(f"`robot.reset_time_s` must be 0 or more, got {self.reset_time_s}")
