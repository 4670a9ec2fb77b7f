"""LeRobot env configs of the lab's envs: light dataclasses only, no simulator import.

The plugin imports this module so that `--env.type=aloha_fast` parses; the simulator module named by a
config's gym entry point (`lerobot_meat.envs.aloha_fast`) is imported by gymnasium when the env is made,
the way LeRobot keeps `envs/configs.py` apart from the simulator modules.
"""

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_meat.observation import ObservationSpec
from lerobot_meat.tasks import (
    KITCHEN_COMPLETE_TASKS,
    METAWORLD_TASKS,
    TASKS,
    TaskSpec,
    kitchen_instruction,
    kitchen_subtasks,
    task_for_gym_id,
)

GYM_NAMESPACE = "lerobot_meat"
# gymnasium calls this with the simulator's "module:Class" and the env's kwargs (`envs.frames` is light).
GYM_ENTRY_POINT = "lerobot_meat.envs.frames:make_lab_env"
# env type -> the simulator class gymnasium imports when one of its envs is made. A new env is one entry here,
# one config class below and one simulator module.
ENTRY_POINTS = {
    "aloha_fast": "lerobot_meat.envs.aloha_fast:AlohaFastEnv",
    "franka_kitchen": "lerobot_meat.envs.franka_kitchen:FrankaKitchenEnv",
    "mw_state": "lerobot_meat.envs.metaworld_state:MetaworldStateEnv",
    "robomimic": "lerobot_meat.envs.robomimic:RobomimicEnv",
}


def register_gym_envs() -> None:
    """Register `lerobot_meat/<gym id>` for every task whose env type is in `ENTRY_POINTS`, lazily.

    The entry point is a string, and so is the simulator it builds, so registering imports no simulator;
    the simulator's module is imported when an env is made.
    """
    import gymnasium as gym  # noqa: PLC0415 - LeRobot 0.4's env configs do not import it: only on first use

    for spec in TASKS.values():
        full_id = f"{GYM_NAMESPACE}/{spec.gym_id}"
        if spec.env_type in ENTRY_POINTS and full_id not in gym.registry:
            gym.register(
                full_id,
                entry_point=GYM_ENTRY_POINT,
                kwargs={"simulator": ENTRY_POINTS[spec.env_type], "task": spec.name},
                nondeterministic=True,
            )


def _task_features(config, spec, env_state_size: int | None = None) -> None:
    """Fill `config.fps` / `episode_length` from the task (checking them) and its features / features_map."""
    if config.fps is None:
        config.fps = spec.fps
    if config.fps != spec.fps:
        raise ValueError(f"`env.fps` of {config.task} is {spec.fps} (its control rate), got {config.fps}")
    if config.episode_length is None:
        config.episode_length = spec.episode_length
    if config.episode_length < 1:
        raise ValueError(f"`env.episode_length` must be >= 1, got {config.episode_length}")
    config.features = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(spec.action_size,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(spec.state_size,)),
    }
    config.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
    for camera in config.cameras:
        config.features[f"pixels/{camera}"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=config.observation.image_shape()
        )
        config.features_map[f"pixels/{camera}"] = f"{OBS_IMAGES}.{camera}"
    if config.environment_state:
        config.features["environment_state"] = PolicyFeature(
            type=FeatureType.ENV, shape=(env_state_size or spec.env_state_size,)
        )
        config.features_map["environment_state"] = OBS_ENV_STATE


class LabEnvConfig:
    """What the lab's env configs share, mixed in before LeRobot's `EnvConfig`: their observation fields as
    the lab's one observation spec, the task's features, and the lazily registered gym id."""

    def _task_spec(self) -> TaskSpec:
        """The task `env.task` names, checked to be one of this env type's tasks."""
        specs = {spec.gym_id: spec for spec in TASKS.values() if spec.env_type == self.type}
        if self.task not in specs:
            raise ValueError(f"`env.task` must be one of {list(specs)}, got {self.task!r}")
        return specs[self.task]

    def _set_task_features(self, spec, env_state_size: int | None = None) -> None:
        """Check the observation against the task, then fill fps, episode length and the features."""
        self.observation.validate(
            spec, "env.", {"image_height": "observation_height", "image_width": "observation_width"}
        )
        _task_features(self, spec, env_state_size)

    @property
    def observation(self) -> ObservationSpec:
        """The observation fields of this config as the lab's one observation spec."""
        return ObservationSpec(
            cameras=list(self.cameras),
            image_height=self.observation_height,
            image_width=self.observation_width,
            environment_state=self.environment_state,
            shadows=getattr(self, "shadows", ObservationSpec.shadows),
        )

    @property
    def package_name(self) -> str:
        return ENTRY_POINTS[self.type].split(":")[0]

    @property
    def gym_id(self) -> str:
        # Registering here rather than when the plugin is imported keeps gymnasium out of the plugin's import
        # on LeRobot 0.4; every process that makes an env (a vector env's workers too) reads this first.
        register_gym_envs()
        return f"{GYM_NAMESPACE}/{self.task}"

    @property
    def instruction(self) -> str:
        """The episode's language instruction (a language-conditioned policy's prompt)."""
        return task_for_gym_id(self.task).instruction

    def sim_settings(self) -> dict:
        """What LeRobot 0.7's `make_env` builds the env from (0.4 never calls it): LeRobot's gym settings,
        with the task's instruction, which 0.7 reports as each env's `task_description` (else the task)."""
        settings = super().sim_settings()
        settings["kwargs"]["instruction"] = self.instruction
        # 0.7's eval videos come from the observation's images: a state-only env observes its video frame.
        settings["kwargs"]["gym_kwargs"] = {**settings["kwargs"]["gym_kwargs"], "frame_in_observation": True}
        return settings


@EnvConfig.register_subclass("aloha_fast")
@dataclass
class AlohaFastEnvConfig(LabEnvConfig, EnvConfig):
    """LeRobot env config of `AlohaFastEnv`: gym-aloha's tasks, rendering only the cameras a policy uses.

    Args:
        task: A registered ALOHA gym id ("AlohaTransferCube-v0" or "AlohaInsertion-v0").
        cameras: Cameras to render, any of "top", "angle", "front_close" (empty: state only, then set
            `environment_state=True` for a policy that needs object poses).
        observation_height / observation_width: Rendered image size (default 480x640, like gym-aloha).
        environment_state: Also observe the object poses as `observation.environment_state`.
        shadows: Render shadows as gym-aloha does (frames then equal gym-aloha's); False is much faster on
            CPU (see docs/benchmarks.md).
        visualization_height / visualization_width: Size of the eval video frames (top camera).
    """

    task: str | None = TASKS["transfer_cube"].gym_id
    fps: int | None = None  # the task's
    episode_length: int | None = None  # the task's
    cameras: list[str] = field(default_factory=lambda: ObservationSpec().cameras)
    observation_height: int = ObservationSpec.image_height
    observation_width: int = ObservationSpec.image_width
    environment_state: bool = ObservationSpec.environment_state
    shadows: bool = ObservationSpec.shadows
    visualization_height: int = 480
    visualization_width: int = 640
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        self._set_task_features(self._task_spec())

    @property
    def gym_kwargs(self) -> dict:
        return {
            "cameras": tuple(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "environment_state": self.environment_state,
            "shadows": self.shadows,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": self.render_mode,
            "max_episode_steps": self.episode_length,
        }


@EnvConfig.register_subclass("franka_kitchen")
@dataclass
class FrankaKitchenEnvConfig(LabEnvConfig, EnvConfig):
    """LeRobot env config of `FrankaKitchenEnv`: gymnasium-robotics' FrankaKitchen-v1, rendered fast.

    Args:
        task: The registered gym id ("FrankaKitchen-v1").
        tasks_to_complete: The episode's subtasks, from `lerobot_meat.tasks.KITCHEN_SUBTASKS`; the default is
            D4RL's "complete" set in D4RL's order. `info["subtask_success"]` follows this order.
        cameras: Cameras to render, any of "overview" (the env's free camera), "left_cap", "right_cap"; empty
            (the default): state only.
        observation_height / observation_width: Rendered image size.
        environment_state: Also observe the objects' joint positions as `observation.environment_state`.
        shadows: Render shadows and reflections (much slower on CPU, see docs/kitchen.md).
        subtask_log: A JSON-lines file that every evaluated episode appends its subtask flags to (for the
            per-subtask rates of `lerobot-meat-stages --subtask_log`); None: no log.
        visualization_height / visualization_width: Size of the eval video frames (overview camera).
    """

    task: str | None = TASKS["franka_kitchen"].gym_id
    fps: int | None = None  # the task's
    episode_length: int | None = None  # the task's
    tasks_to_complete: list[str] = field(default_factory=lambda: list(KITCHEN_COMPLETE_TASKS))
    cameras: list[str] = field(default_factory=list)
    observation_height: int = ObservationSpec.image_height
    observation_width: int = ObservationSpec.image_width
    environment_state: bool = True
    shadows: bool = False
    subtask_log: str | None = None
    visualization_height: int = 480
    visualization_width: int = 640
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        spec = self._task_spec()
        kitchen_subtasks(self.tasks_to_complete, "`env.tasks_to_complete`")
        self._set_task_features(spec)

    @property
    def instruction(self) -> str:
        return kitchen_instruction(self.tasks_to_complete)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "tasks_to_complete": tuple(self.tasks_to_complete),
            "cameras": tuple(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "environment_state": self.environment_state,
            "shadows": self.shadows,
            "subtask_log": self.subtask_log,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": self.render_mode,
            "episode_length": self.episode_length,
            "max_episode_steps": self.episode_length,
        }


@EnvConfig.register_subclass("robomimic")
@dataclass
class RobomimicEnvConfig(LabEnvConfig, EnvConfig):
    """LeRobot env config of RoboMimic's robosuite tasks (`lerobot_meat.envs.robomimic`).

    Args:
        task: robosuite's env name: "ToolHang" or "TwoArmTransport" (the paper's), or "Lift",
            "PickPlaceCan", "NutAssemblySquare".
        cameras: Cameras to render (robosuite's names, e.g. "agentview", "robot0_eye_in_hand",
            "shouldercamera0"); default agentview, as the paper.
        observation_height / observation_width: Rendered image size (default 480x640, as the paper).
        environment_state: Also observe robosuite's object state (RoboMimic's `object` key).
        visualization_camera / visualization_height / visualization_width: The eval videos' camera and size.
    """

    task: str | None = "ToolHang"
    fps: int | None = None  # the task's (20 Hz)
    episode_length: int | None = None  # the task's (the paper's Table 9: 700 Tool Hang, 600 Transport)
    cameras: list[str] = field(default_factory=lambda: ["agentview"])
    observation_height: int = ObservationSpec.image_height
    observation_width: int = ObservationSpec.image_width
    environment_state: bool = False
    visualization_camera: str = "agentview"
    visualization_height: int = 480
    visualization_width: int = 640
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        spec = self._task_spec()
        if self.visualization_camera not in spec.cameras:
            raise ValueError(
                f"`env.visualization_camera` must be in {list(spec.cameras)}, "
                f"got {self.visualization_camera!r}"
            )
        self._set_task_features(spec)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "cameras": tuple(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "environment_state": self.environment_state,
            "visualization_camera": self.visualization_camera,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": self.render_mode,
            "max_episode_steps": self.episode_length,
        }


@EnvConfig.register_subclass("mw_state")
@dataclass
class MetaworldStateEnvConfig(LabEnvConfig, EnvConfig):
    """LeRobot env config of `MetaworldStateEnv`: a MetaWorld task observed through its state, unrendered.

    LeRobot's own `metaworld` env observes a 480x480 image and the 4-d `agent_pos` only, so the objects and
    the goal are seen only in the image, which is slow to render on a CPU (docs/metaworld.md). This env steps
    the same MetaWorld task, built and seeded as LeRobot's is, and observes its state instead.

    Args:
        task: A registered MetaWorld task in LeRobot's spelling ("metaworld-push-v3"), one of MT10's.
        environment_state: Observe the objects, the previous step and the goal (35 values) as
            `observation.environment_state` (else the policy sees the arm only).
        task_code: Append the one-hot code of the task among MT10's (`lerobot_meat.tasks.metaworld_task_code`)
            to `observation.environment_state`, for a policy trained on several tasks.
        cameras: Cameras to render besides: empty (the default) or ["corner2"], LeRobot's camera.
        observation_height / observation_width: Rendered image size.
        visualization_height / visualization_width: Size of the eval video frames (corner2).
    """

    task: str | None = f"metaworld-{METAWORLD_TASKS[1]}"
    fps: int | None = None  # the task's
    episode_length: int | None = None  # the task's
    environment_state: bool = True
    task_code: bool = False
    cameras: list[str] = field(default_factory=list)
    observation_height: int = 480
    observation_width: int = 480
    visualization_height: int = 480
    visualization_width: int = 480
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        spec = self._task_spec()
        if self.task_code and not self.environment_state:
            raise ValueError(
                "`env.task_code` is part of the environment state: it needs `env.environment_state`"
            )
        self._set_task_features(spec, spec.env_state_size + (len(METAWORLD_TASKS) if self.task_code else 0))

    @property
    def gym_kwargs(self) -> dict:
        return {
            "cameras": tuple(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "environment_state": self.environment_state,
            "task_code": self.task_code,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": self.render_mode,
            "max_episode_steps": self.episode_length,
        }
