"""`aloha_fast`: gym-aloha's joint-space ALOHA tasks that render only the cameras a policy uses.

gym-aloha's tasks render three 480x640 cameras on every step (~200 ms here) whatever the policy needs, and
LeRobot's `aloha` env config cannot change the image size. This env runs gym-aloha's own tasks, assets,
object sampling and rewards, and renders only `cameras` at `observation_height` x `observation_width`.
Observations use gym-aloha's `pixels_agent_pos` layout (`pixels/<camera>`, `agent_pos`), optionally with
`environment_state` (object poses); `info["reward_stage"]` holds the step's reward stage (0-4).

    lerobot-eval --policy.path=... --env.type=aloha_fast --env.task=AlohaTransferCube-v0
"""

import collections
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from gym_aloha.constants import ASSETS_DIR, DT
from gym_aloha.env import AlohaEnv
from gym_aloha.tasks.sim import InsertionTask, TransferCubeTask
from gymnasium import spaces
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

# Our camera names -> MuJoCo camera ids in gym-aloha's scene.
CAMERAS = {"top": "top", "angle": "angle", "front_close": "front_close"}
# gym ids -> (gym-aloha task name, environment_state size)
TASKS = {"AlohaTransferCube-v0": ("transfer_cube", 7), "AlohaInsertion-v0": ("insertion", 14)}
GYM_NAMESPACE = "lerobot_meat"


class _SelectiveRendering:
    """Mixin for gym-aloha's joint-space tasks: render only the configured cameras at the configured size."""

    cameras: tuple[str, ...] = ("top",)
    height: int = 480
    width: int = 640
    shadows: bool = True

    def get_observation(self, physics):
        observation = collections.OrderedDict()
        observation["qpos"] = self.get_qpos(physics)
        observation["qvel"] = self.get_qvel(physics)
        observation["env_state"] = self.get_env_state(physics)
        # Shadows (a 4096^2 shadow map) are most of the software-rendering cost on CPU.
        flags = None if self.shadows else {"shadow": False}
        observation["images"] = {
            camera: physics.render(
                self.height, self.width, camera_id=CAMERAS[camera], render_flag_overrides=flags
            )
            for camera in self.cameras
        }
        return observation


class _TransferCube(_SelectiveRendering, TransferCubeTask):
    pass


class _Insertion(_SelectiveRendering, InsertionTask):
    pass


_TASK_CLASSES = {"transfer_cube": (_TransferCube, "bimanual_viperx_transfer_cube.xml"),
                 "insertion": (_Insertion, "bimanual_viperx_insertion.xml")}  # fmt: skip


class FastAlohaEnv(AlohaEnv):
    """gym-aloha's `AlohaEnv` (same reset seeding, actions, rewards and success) with selective rendering."""

    def __init__(
        self,
        task: str,
        cameras: tuple[str, ...] = ("top",),
        observation_height: int = 480,
        observation_width: int = 640,
        environment_state: bool = False,
        shadows: bool = True,
        render_mode: str = "rgb_array",
        visualization_height: int = 480,
        visualization_width: int = 640,
    ):
        self.cameras = tuple(cameras)
        self.with_environment_state = environment_state
        self.shadows = shadows
        super().__init__(
            task,
            obs_type="pixels_agent_pos",
            render_mode=render_mode,
            observation_width=observation_width,
            observation_height=observation_height,
            visualization_width=visualization_width,
            visualization_height=visualization_height,
        )
        image_space = spaces.Box(0, 255, (observation_height, observation_width, 3), dtype=np.uint8)
        observation_spaces = {
            "pixels": spaces.Dict({camera: image_space for camera in self.cameras}),
            "agent_pos": self.observation_space["agent_pos"],
        }
        if environment_state:
            size = _TASK_CLASSES[task][0].get_env_state(self._env.physics).shape[0]
            observation_spaces["environment_state"] = spaces.Box(-1000.0, 1000.0, (size,), dtype=np.float64)
        if not self.cameras:
            del observation_spaces["pixels"]
        self.observation_space = spaces.Dict(observation_spaces)

    def _make_env_task(self, task_name):
        if task_name not in _TASK_CLASSES:
            raise ValueError(f"task must be one of {sorted(_TASK_CLASSES)}, got {task_name!r}")
        task_cls, xml = _TASK_CLASSES[task_name]
        task = task_cls()
        task.cameras, task.height, task.width = self.cameras, self.observation_height, self.observation_width
        task.shadows = self.shadows
        physics = mujoco.Physics.from_xml_path(str(ASSETS_DIR / xml))
        # time limit is set by gym's TimeLimit wrapper (max_episode_steps), as in gym-aloha
        return control.Environment(
            physics, task, float("inf"), control_timestep=DT, n_sub_steps=None, flat_observation=False
        )

    def _format_raw_obs(self, raw_obs):
        self._last_images = raw_obs["images"]
        observation = {"agent_pos": raw_obs["qpos"]}
        if self.cameras:
            observation["pixels"] = {camera: image.copy() for camera, image in raw_obs["images"].items()}
        if self.with_environment_state:
            observation["environment_state"] = raw_obs["env_state"]
        return observation

    @property
    def physics(self) -> mujoco.Physics:
        """The simulation's dm_control physics (read-only use: object and finger poses)."""
        return self._env.physics

    def step(self, action):
        observation, reward, terminated, truncated, info = super().step(action)
        info["reward_stage"] = int(reward)
        return observation, reward, terminated, truncated, info

    def reset(self, seed=None, options=None):
        observation, info = super().reset(seed=seed, options=options)
        info["reward_stage"] = 0
        return observation, info

    def render(self):
        """The top camera at the visualization size (for eval videos); reuses the observation's frame when
        it has the same size."""
        same_size = (self.visualization_height, self.visualization_width) == (
            self.observation_height,
            self.observation_width,
        )
        if same_size and "top" in getattr(self, "_last_images", {}):
            return self._last_images["top"]
        flags = None if self.shadows else {"shadow": False}
        return self._env.physics.render(
            self.visualization_height, self.visualization_width, camera_id="top", render_flag_overrides=flags
        )


def register_gym_envs() -> None:
    for gym_id, (task, _) in TASKS.items():
        full_id = f"{GYM_NAMESPACE}/{gym_id}"
        if full_id not in gym.registry:
            gym.register(full_id, entry_point=FastAlohaEnv, kwargs={"task": task}, nondeterministic=True)


@EnvConfig.register_subclass("aloha_fast")
@dataclass
class AlohaFastEnv(EnvConfig):
    """LeRobot env config for `FastAlohaEnv`.

    Args:
        task: "AlohaTransferCube-v0" or "AlohaInsertion-v0".
        cameras: Cameras to render, any of "top", "angle", "front_close" (empty: state only, then set
            `environment_state=True` for a policy that needs object poses).
        observation_height / observation_width: Rendered image size (default 480x640, like gym-aloha).
        environment_state: Also observe the object poses as `observation.environment_state`.
        shadows: Render shadows as gym-aloha does (frames then equal gym-aloha's); False is ~2-3x faster on
            CPU.
        visualization_height / visualization_width: Size of the eval video frames (top camera).
    """

    task: str | None = "AlohaTransferCube-v0"
    fps: int = 50
    episode_length: int = 400
    cameras: list[str] = field(default_factory=lambda: ["top"])
    observation_height: int = 480
    observation_width: int = 640
    environment_state: bool = False
    shadows: bool = True
    visualization_height: int = 480
    visualization_width: int = 640
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"`env.task` must be one of {list(TASKS)}, got {self.task!r}")
        unknown = [camera for camera in self.cameras if camera not in CAMERAS]
        if unknown:
            raise ValueError(f"`env.cameras` entries must be in {list(CAMERAS)}, unknown: {unknown}")
        if not self.cameras and not self.environment_state:
            raise ValueError(
                "`env.cameras` is empty and `env.environment_state` is False: nothing to observe"
            )
        if self.observation_height < 1 or self.observation_width < 1 or self.episode_length < 1:
            raise ValueError(
                "`env.observation_height`, `env.observation_width` and `env.episode_length` must be >= 1"
            )
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        for camera in self.cameras:
            shape = (self.observation_height, self.observation_width, 3)
            self.features[f"pixels/{camera}"] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
            self.features_map[f"pixels/{camera}"] = f"{OBS_IMAGES}.{camera}"
        if self.environment_state:
            size = TASKS[self.task][1]
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(size,))
            self.features_map["environment_state"] = OBS_ENV_STATE

    @property
    def package_name(self) -> str:
        # LeRobot's make_env imports this when the gym id is not registered yet; importing it registers them.
        return __name__

    @property
    def gym_id(self) -> str:
        return f"{GYM_NAMESPACE}/{self.task}"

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


register_gym_envs()
