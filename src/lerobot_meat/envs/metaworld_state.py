"""`mw_state`: a MetaWorld task with LeRobot's observation keys, observed through its state.

The task is built as LeRobot's own `metaworld` env builds it (`MT1(task, seed=42)`, its first train task, the
goal and object positions drawn anew at every reset, an episode that ends on success). Unlike it, a seeded
reset draws that layout from its seed: MetaWorld's `reset` ignores its seed, and LeRobot's env leaves the
layouts to NumPy's global generator, so there an episode's seed does not fix its layout. Here it does, so
held-out seeds are held-out layouts. What differs besides is the observation:

- `agent_pos` (4,): the hand position and the gripper opening (LeRobot's `agent_pos`);
- `environment_state` (35,): the two objects' position and quaternion, the previous step's 18 values and the
  goal position (MetaWorld's observation after `agent_pos`), followed, with `task_code`, by the task's one-hot
  code among MT10's (10,);
- `pixels/corner2` (H, W, 3) uint8 only when asked for (rendering is most of a step's cost on a CPU:
  docs/metaworld.md).

The reward is the stage reached (1 once the task has succeeded), so `lerobot-eval`'s `max_reward` and
`lerobot-meat-stages` read success as for the lab's other envs; MetaWorld's shaped reward is kept in
`info["shaped_reward"]`.

    lerobot-eval --policy.path=... --env.type=mw_state --env.task=metaworld-push-v3

The type is not called `metaworld_state`: LeRobot 0.4's `make_env` sends every env type containing
"metaworld" to its own MetaWorld env.
"""

from __future__ import annotations

import numpy as np
from gymnasium import Env, spaces

from lerobot_meat.envs.configs import register_gym_envs
from lerobot_meat.extras import missing_extra
from lerobot_meat.tasks import METAWORLD_STATE_SIZE, METAWORLD_TASKS, get_task, metaworld_task_code

try:
    import metaworld
    from metaworld.policies import ENV_POLICY_MAP

    from lerobot_meat.envs.rendering import OffscreenRenderer
except ImportError as error:
    raise missing_extra("metaworld", error) from error

CAMERA = "corner2"
# LeRobot's metaworld env moves the corner2 camera here (and flips its frames), after Seo et al. 2022.
CORNER2_POSITION = (0.75, 0.075, 0.7)
BENCHMARK_SEED = 42  # LeRobot's `MT1(task, seed=42)`: which train task (object and goal ranges) is used


def make_metaworld_env(env_name: str):
    """MetaWorld's env of `env_name` ("push-v3") set up as LeRobot's metaworld env sets it up (its corner2
    camera moved as LeRobot moves it), its layouts drawn from its own generator (`env.seed(seed)` fixes the
    next ones). It renders nothing itself: `MetaworldStateEnv` renders with `OffscreenRenderer`."""
    if env_name not in METAWORLD_TASKS:
        raise ValueError(f"MetaWorld task must be one of {list(METAWORLD_TASKS)}, got {env_name!r}")
    benchmark = metaworld.MT1(env_name, seed=BENCHMARK_SEED)
    env = benchmark.train_classes[env_name]()
    env.set_task(benchmark.train_tasks[0])
    env.model.cam_pos[env.model.camera(CAMERA).id] = CORNER2_POSITION
    env.reset()
    env._freeze_rand_vec = False  # noqa: SLF001 - as LeRobot's env: a new goal and object layout per reset
    env.seeded_rand_vec = True  # drawn from the env's generator, which a seeded reset seeds
    return env


def expert_policy(env_name: str):
    """MetaWorld's scripted expert of `env_name`: `get_action(metaworld_observation)` -> (4,) action."""
    return ENV_POLICY_MAP[env_name]()


class MetaworldStateEnv(Env):
    """A MetaWorld task (MetaWorld's physics, seeding and success check) with LeRobot's observation keys."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(
        self,
        task: str = "metaworld_push",
        cameras: tuple[str, ...] = (),
        observation_height: int = 480,
        observation_width: int = 480,
        environment_state: bool = True,
        task_code: bool = False,
        render_mode: str = "rgb_array",
        visualization_height: int = 480,
        visualization_width: int = 480,
    ):
        spec = get_task(task)
        unknown = [camera for camera in cameras if camera != CAMERA]
        if unknown:
            raise ValueError(f"cameras must be empty or [{CAMERA!r}], unknown: {unknown}")
        self.task = task
        self.task_description = spec.instruction  # LeRobot's eval reads it as the episode's task
        self.cameras = tuple(cameras)
        self.observation_height, self.observation_width = observation_height, observation_width
        self.visualization_height, self.visualization_width = visualization_height, visualization_width
        self.with_environment_state = environment_state
        self.render_mode = render_mode
        self.env_name = spec.gym_id.removeprefix("metaworld-")
        self.code = np.asarray(metaworld_task_code(spec.gym_id)) if task_code else np.zeros(0)
        self._env = make_metaworld_env(self.env_name)
        self._renderers: dict[tuple[int, int], OffscreenRenderer] = {}
        self.action_space = spaces.Box(-1.0, 1.0, (spec.action_size,), dtype=np.float32)
        observation_spaces = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (spec.state_size,), dtype=np.float64),
        }
        if environment_state:
            size = spec.env_state_size + len(self.code)
            observation_spaces["environment_state"] = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float64)
        if self.cameras:
            image = spaces.Box(0, 255, (observation_height, observation_width, 3), dtype=np.uint8)
            observation_spaces["pixels"] = spaces.Dict({CAMERA: image})
        self.observation_space = spaces.Dict(observation_spaces)
        self._succeeded = False
        self.metaworld_observation = np.zeros(0)  # MetaWorld's own (39,) of the last step

    @property
    def metaworld_env(self):
        """MetaWorld's own env (its expert policy acts on `metaworld_observation`)."""
        return self._env

    def _observation(self, raw: np.ndarray) -> dict:
        self.metaworld_observation = raw
        observation = {"agent_pos": raw[:METAWORLD_STATE_SIZE].astype(np.float64)}
        if self.with_environment_state:
            observation["environment_state"] = np.concatenate([raw[METAWORLD_STATE_SIZE:], self.code])
        if self.cameras:
            observation["pixels"] = {CAMERA: self._frame(self.observation_height, self.observation_width)}
        return observation

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.seed(seed)
        raw, _ = self._env.reset()
        self._succeeded = False
        return self._observation(raw), {"is_success": False}

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        raw, shaped_reward, _, truncated, info = self._env.step(action)
        self._succeeded = self._succeeded or bool(info.get("success", 0.0))
        info = {**info, "is_success": self._succeeded, "shaped_reward": float(shaped_reward)}
        return self._observation(raw), float(self._succeeded), self._succeeded, bool(truncated), info

    def _frame(self, height: int, width: int) -> np.ndarray:
        """The corner2 camera at this size, the right way up (its frames are flipped, as LeRobot notes)."""
        if (height, width) not in self._renderers:
            self._renderers[(height, width)] = OffscreenRenderer(self._env.model, height, width)
        frame = self._renderers[(height, width)].render(self._env.data, CAMERA)
        return np.flip(frame, (0, 1)).copy()

    def render(self) -> np.ndarray:
        """The corner2 camera at the visualization size (eval videos)."""
        return self._frame(self.visualization_height, self.visualization_width)

    def close(self):
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        self._env.close()


# Importing this module makes `gym.make("lerobot_meat/metaworld-push-v3")` work without a config.
register_gym_envs()
