"""`aloha_fast`: gym-aloha's joint-space ALOHA tasks that render only the cameras a policy uses.

gym-aloha's tasks render three 480x640 cameras on every step (~200 ms here) whatever the policy needs, and
LeRobot's `aloha` env config cannot change the image size. This env runs gym-aloha's own tasks, assets,
object sampling and rewards, and renders only `cameras` at `observation_height` x `observation_width`.
Observations use gym-aloha's `pixels_agent_pos` layout (`pixels/<camera>`, `agent_pos`), optionally with
`environment_state` (object poses); `info["reward_stage"]` holds the step's reward stage (0-4).

    lerobot-eval --policy.path=... --env.type=aloha_fast --env.task=AlohaTransferCube-v0
"""

import collections

import numpy as np
from gymnasium import spaces

from lerobot_meat.envs.configs import register_gym_envs
from lerobot_meat.extras import missing_extra
from lerobot_meat.tasks import get_task

try:
    from dm_control import mujoco
    from dm_control.rl import control
    from gym_aloha.constants import ASSETS_DIR, DT
    from gym_aloha.env import AlohaEnv
    from gym_aloha.tasks.sim import InsertionTask, TransferCubeTask
except ImportError as error:
    raise missing_extra("aloha", error) from error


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
            camera: physics.render(self.height, self.width, camera_id=camera, render_flag_overrides=flags)
            for camera in self.cameras
        }
        return observation


class _TransferCube(_SelectiveRendering, TransferCubeTask):
    pass


class _Insertion(_SelectiveRendering, InsertionTask):
    pass


_TASK_CLASSES = {"transfer_cube": (_TransferCube, "bimanual_viperx_transfer_cube.xml"),
                 "insertion": (_Insertion, "bimanual_viperx_insertion.xml")}  # fmt: skip


class AlohaFastEnv(AlohaEnv):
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
        # LeRobot 0.6's env check reads `task` (set by AlohaEnv) and `task_description` from every env.
        self.task_description = get_task(task).instruction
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
            size = get_task(task).env_state_size
            observation_spaces["environment_state"] = spaces.Box(-1000.0, 1000.0, (size,), dtype=np.float64)
        if not self.cameras:
            del observation_spaces["pixels"]
        self.observation_space = spaces.Dict(observation_spaces)

    def _make_env_task(self, task_name):
        get_task(task_name)  # a clear error for an unregistered task
        if task_name not in _TASK_CLASSES:
            raise ValueError(f"the aloha_fast env simulates {sorted(_TASK_CLASSES)}, not {task_name!r}")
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


# Importing this module makes `gym.make("lerobot_meat/<gym id>")` work without going through a config.
register_gym_envs()
