"""`franka_kitchen`: gymnasium-robotics' FrankaKitchen-v1 with LeRobot's observation keys and fast rendering.

The kitchen's own physics, actions (9 joint velocities in [-1, 1]), observation noise and subtask checks run
unchanged; this env maps them onto what LeRobot expects and renders only the cameras a policy uses:

- `agent_pos` (9,): the robot's joint positions (7 arm joints, 2 fingers), as the kitchen observes them
  (with its observation noise); `environment_state` (21,): the kitchen objects' joint positions;
  `pixels/<camera>` (H, W, 3) uint8 only for the configured cameras.
- The reward is the number of the episode's subtasks completed so far (a stage, as ALOHA's rewards are), so
  `lerobot-eval`'s per-episode `max_reward` is the number of subtasks completed and p1..p4 follow from it.
- `info["is_success"]`: every subtask is done (the episode then terminates); `info["subtask_success"]`
  (n_tasks,) bool: which subtasks are done, in the order of `tasks_to_complete`.
- With `subtask_log`, every explicitly seeded episode appends one JSON line (seed, steps, tasks, completion
  flags, completion order) to that file when it ends: `lerobot-eval` keeps only rewards and success, and
  per-subtask rates need the flags (`evaluation.stage_success.subtask_rates`).

The model's rendering defaults (a 2560x1920 offscreen buffer, 8x multisampling, shadows, reflections) are
slow on CPU; frames here use a buffer of the image size, no multisampling and, unless `shadows`, no shadows or
reflections.

    lerobot-eval --policy.path=... --env.type=franka_kitchen --eval.n_episodes=50
"""

import json
from pathlib import Path

import numpy as np
from gymnasium import Env, spaces

from lerobot_meat.envs.configs import register_gym_envs
from lerobot_meat.extras import missing_extra
from lerobot_meat.tasks import (
    KITCHEN_CAMERAS,
    KITCHEN_COMPLETE_TASKS,
    get_task,
    kitchen_instruction,
    kitchen_subtasks,
)

try:
    import mujoco
    from gymnasium_robotics.envs.franka_kitchen.franka_env import DEFAULT_CAMERA_CONFIG
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv

    from lerobot_meat.envs.rendering import OffscreenRenderer
except ImportError as error:
    raise missing_extra("kitchen", error) from error

# Slices of the kitchen's 59-d observation: robot qpos (9), qvel (9), object qpos (21), object qvel (20).
ROBOT_QPOS = slice(0, 9)
OBJECT_QPOS = slice(18, 39)


def check_tasks(tasks) -> tuple[str, ...]:
    """`tasks` as a tuple, or a ValueError naming the kitchen's subtasks."""
    return kitchen_subtasks(tasks, "tasks_to_complete")


class KitchenRenderer(OffscreenRenderer):
    """The kitchen's cameras at one size, fast; "overview" is the env's own free camera."""

    def __init__(self, model, height: int, width: int, shadows: bool = False):
        super().__init__(model, height, width, shadows)
        self.free_camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, self.free_camera)
        for key, value in DEFAULT_CAMERA_CONFIG.items():
            if isinstance(value, np.ndarray):
                getattr(self.free_camera, key)[:] = value
            else:
                setattr(self.free_camera, key, value)

    def render(self, data, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 frame of `camera` ("overview" is the env's free camera)."""
        return super().render(data, self.free_camera if camera == "overview" else camera)


class FrankaKitchenEnv(Env):
    """FrankaKitchen-v1 (same physics, noise, seeding and subtask checks) with LeRobot's observation keys."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        task: str = "franka_kitchen",
        tasks_to_complete: tuple[str, ...] = KITCHEN_COMPLETE_TASKS,
        cameras: tuple[str, ...] = (),
        observation_height: int = 480,
        observation_width: int = 640,
        environment_state: bool = True,
        shadows: bool = False,
        render_mode: str = "rgb_array",
        visualization_height: int = 480,
        visualization_width: int = 640,
        episode_length: int | None = None,
        subtask_log: str | None = None,
    ):
        spec = get_task(task)
        unknown = [camera for camera in cameras if camera not in KITCHEN_CAMERAS]
        if unknown:
            raise ValueError(f"cameras must be in {list(KITCHEN_CAMERAS)}, unknown: {unknown}")
        self.task = task
        self.tasks = check_tasks(tasks_to_complete)
        self.task_description = kitchen_instruction(self.tasks)  # LeRobot 0.6's env check reads it
        self.cameras = tuple(cameras)
        self.observation_height, self.observation_width = observation_height, observation_width
        self.visualization_height, self.visualization_width = visualization_height, visualization_width
        self.with_environment_state = environment_state
        self.shadows = shadows
        self.render_mode = render_mode
        self.subtask_log = Path(subtask_log) if subtask_log else None
        # Truncating here too (gym's TimeLimit does it outside) lets the episode's end be logged.
        self.episode_length = episode_length or spec.episode_length
        self._kitchen = KitchenEnv(tasks_to_complete=list(self.tasks))
        self._renderers: dict[tuple[int, int], KitchenRenderer] = {}
        self._completed: list[str] = []
        self._seed: int | None = None
        self._steps = 0
        self._logged = True

        self.action_space = spaces.Box(-1.0, 1.0, (spec.action_size,), dtype=np.float32)
        observation_spaces = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (spec.state_size,), dtype=np.float64),
        }
        if environment_state:
            observation_spaces["environment_state"] = spaces.Box(
                -np.inf, np.inf, (spec.env_state_size,), dtype=np.float64
            )
        if self.cameras:
            image = spaces.Box(0, 255, (observation_height, observation_width, 3), dtype=np.uint8)
            observation_spaces["pixels"] = spaces.Dict({camera: image for camera in self.cameras})
        self.observation_space = spaces.Dict(observation_spaces)

    @property
    def model(self):
        """The kitchen's MuJoCo model (the scripted demonstrations read sites and Jacobians from it)."""
        return self._kitchen.model

    @property
    def data(self):
        return self._kitchen.data

    def position_limits(self) -> np.ndarray:
        """(9, 2) the joint position bounds the kitchen clips its position targets to."""
        return self._kitchen.robot_env.robot_pos_bound[:9].copy()

    def _renderer(self, height: int, width: int) -> KitchenRenderer:
        if (height, width) not in self._renderers:
            self._renderers[(height, width)] = KitchenRenderer(self.model, height, width, self.shadows)
        return self._renderers[(height, width)]

    def _observation(self, kitchen_observation: dict) -> dict:
        vector = kitchen_observation["observation"]
        observation = {"agent_pos": vector[ROBOT_QPOS].copy()}
        if self.with_environment_state:
            observation["environment_state"] = vector[OBJECT_QPOS].copy()
        if self.cameras:
            renderer = self._renderer(self.observation_height, self.observation_width)
            observation["pixels"] = {camera: renderer.render(self.data, camera) for camera in self.cameras}
        return observation

    @property
    def completed(self) -> tuple[str, ...]:
        """The episode's subtasks completed so far, in the order they were completed."""
        return tuple(self._completed)

    def subtask_flags(self) -> np.ndarray:
        """(n_tasks,) bool: which of `tasks_to_complete` are done, in that order."""
        return np.array([task in self._completed for task in self.tasks], dtype=bool)

    def _info(self) -> dict:
        flags = self.subtask_flags()
        return {"is_success": bool(flags.all()), "subtask_success": flags, "reward_stage": int(flags.sum())}

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        kitchen_observation, _ = self._kitchen.reset(seed=seed)
        self._completed = []
        self._steps = 0
        self._seed = seed
        # Only explicitly seeded episodes are logged: a vector env's automatic resets are not evaluated ones.
        self._logged = seed is None
        return self._observation(kitchen_observation), self._info()

    def step(self, action):
        kitchen_observation, _, terminated, truncated, kitchen_info = self._kitchen.step(np.asarray(action))
        # The kitchen's info lists are shared objects that it mutates: copy what is kept.
        for name in list(kitchen_info["episode_task_completions"]):
            if name not in self._completed:
                self._completed.append(name)
        self._steps += 1
        info = self._info()
        terminated = bool(info["is_success"])
        truncated = truncated or self._steps >= self.episode_length
        if self.subtask_log and not self._logged and (terminated or truncated):
            self._log_episode()
        return (
            self._observation(kitchen_observation),
            float(info["reward_stage"]),
            terminated,
            truncated,
            info,
        )

    def _log_episode(self) -> None:
        record = {
            "seed": self._seed,
            "steps": self._steps,
            "tasks": list(self.tasks),
            "completed": self.subtask_flags().tolist(),
            "completion_order": list(self._completed),
        }
        self.subtask_log.parent.mkdir(parents=True, exist_ok=True)
        with self.subtask_log.open("a") as file:  # one short appended line per episode: whole lines survive
            file.write(json.dumps(record) + "\n")
        self._logged = True

    def render(self):
        """The overview camera at the visualization size (eval videos)."""
        renderer = self._renderer(self.visualization_height, self.visualization_width)
        return renderer.render(self.data, "overview")

    def close(self):
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        self._kitchen.close()


# Importing this module makes `gym.make("lerobot_meat/FrankaKitchen-v1")` work without going through a config.
register_gym_envs()
