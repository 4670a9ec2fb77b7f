"""`robomimic`: RoboMimic's robosuite tasks (Tool Hang, Transport, and Lift / Can / Square) for lerobot-eval.

Built like LeRobot's LIBERO wrapper: robosuite's own task, controller and success check inside a gymnasium
env. The robots and controller are RoboMimic's: one Panda (two, "opposed", for TwoArmTransport), robosuite
1.5's default composite OSC_POSE controller (delta end-effector pose + gripper, 7 values per arm in [-1, 1])
at 20 Hz, sparse reward. Observations use the `pixels_agent_pos` layout:

    pixels/<camera>     (H, W, 3) uint8, upright (robosuite renders upside down, OpenGL's convention)
    agent_pos           (9 * arms,) per arm: eef_pos (3), eef_quat (4, x y z w), gripper_qpos (2)
    environment_state   robosuite's `object-state` (RoboMimic's `object` key), with `environment_state=True`

`agent_pos` is what `lerobot-meat-convert --format=robomimic` writes as `observation.state` (the keys of
`tasks.ROBOMIMIC_STATE_KEYS`), and `info["is_success"]` is the task's `_check_success()`; an episode
terminates on success.

    lerobot-eval --policy.path=... --env.type=robomimic --env.task=ToolHang

The helpers `make_robosuite_env`, `load_state`, `low_dim` and `render` are shared with the converter, which
re-renders a dataset's states through exactly this code.
"""

import logging

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_meat.envs.configs import register_gym_envs
from lerobot_meat.extras import missing_extra
from lerobot_meat.tasks import ROBOMIMIC_STATE_KEYS, TaskSpec, find_task, task_for_gym_id

# robosuite logs these at import (a missing private macro file, optional robot models and an IK solver that
# no RoboMimic task uses): informative for robosuite's developers, noise in every lerobot-eval run.
_IMPORT_NOTICES = ("private macro file", "setup_macros.py", "robosuite_models", "mink-based whole-body IK")


class _DropImportNotices(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not any(notice in record.getMessage() for notice in _IMPORT_NOTICES)


# The filter sits on robosuite's own logger before robosuite creates it, so that only these notices go.
logging.getLogger("robosuite_logs").addFilter(_DropImportNotices())

try:
    import robosuite
except ImportError as error:
    raise missing_extra("robomimic", error) from error

# Each task's robots: RoboMimic's, one Panda unless listed.
ROBOTS: dict[str, tuple[list[str], str]] = {"TwoArmTransport": (["Panda", "Panda"], "opposed")}
ENV_STATE_KEY = "object-state"  # RoboMimic stores it as `object`


def arms_of(task: TaskSpec) -> int:
    return len(ROBOTS.get(task.gym_id, (["Panda"], ""))[0])


def make_robosuite_env(task: TaskSpec, offscreen: bool):
    """A robosuite env of `task` with RoboMimic's robots and controller (`offscreen`: able to render)."""
    robots, configuration = ROBOTS.get(task.gym_id, (["Panda"], None))
    kwargs = {"env_configuration": configuration} if configuration else {}
    return robosuite.make(
        task.gym_id,
        robots=robots if len(robots) > 1 else robots[0],
        controller_configs=robosuite.load_composite_controller_config(robot="Panda"),
        has_renderer=False,
        has_offscreen_renderer=offscreen,
        use_camera_obs=False,  # cameras are rendered by `render` at the size asked for
        ignore_done=True,  # the episode length is gymnasium's TimeLimit's (the task's Table 9 length)
        reward_shaping=False,
        control_freq=task.fps,
        # hard_reset stays on (robosuite's default): without it, sensors keep reading the previous model's
        # data after `reset_from_xml_string`, which re-rendering a dataset's scenes calls.
        hard_reset=True,
        **kwargs,
    )


def load_state(env, state: np.ndarray) -> None:
    """Put the simulation into a flattened MuJoCo state ([time, qpos, qvel], as RoboMimic stores `states`)."""
    env.sim.set_state_from_flattened(np.asarray(state, dtype=np.float64))
    env.sim.forward()


def low_dim(env, task: TaskSpec) -> tuple[np.ndarray, np.ndarray]:
    """(agent_pos (9 * arms,), environment_state (task.env_state_size,)) of the current simulation state."""
    # Observables cache their values per simulation step, so after `load_state` they must be recomputed; and
    # the object-to-gripper sensors read the gripper pose from that cache before it is refreshed in the same
    # pass, so the first pass fills the cache and the second reads current values throughout.
    env._update_observables(force=True)
    observation = env._get_observations(force_update=True)
    agent_pos = np.concatenate(
        [observation[f"robot{arm}_{key}"] for arm in range(arms_of(task)) for key in ROBOMIMIC_STATE_KEYS]
    )
    return agent_pos.astype(np.float64), np.asarray(observation[ENV_STATE_KEY], dtype=np.float64)


def free_simulation(env) -> None:
    """Free `env`'s MjSim and its GL context now, with that context current.

    robosuite replaces its MjSim on a hard reset without freeing the old one, whose render context sits in a
    reference cycle and is freed whenever the garbage collector runs. Its `mjr_freeContext` then deletes the
    GL objects of whichever context is current at that moment (the new one's, or another env's), and those
    frames come out garbled. Freed here, with its own context current, it takes nothing else with it.
    """
    if env.sim is None:
        return
    context = env.sim._render_context_offscreen
    if context is not None:
        context.gl_ctx.make_current()
    env._destroy_sim()


def reset(env, model_xml: str | None = None) -> None:
    """`env.reset()`, or `env.reset_from_xml_string(model_xml)`, freeing the old simulation first."""
    free_simulation(env)
    if model_xml is None:
        env.reset()
    else:
        env.reset_from_xml_string(model_xml)


def close(env) -> None:
    """`env.close()`, freeing the simulation with its own GL context current."""
    free_simulation(env)
    env.close()


def render(env, camera: str, height: int, width: int) -> np.ndarray:
    """One camera's (height, width, 3) uint8 frame, upright."""
    # robosuite makes its GL context current only when it creates it; another context made current since
    # (a second env's, a MuJoCo renderer's) would get this frame instead.
    context = getattr(env.sim, "_render_context_offscreen", None)
    if context is not None:
        context.gl_ctx.make_current()
    frame = env.sim.render(camera_name=camera, height=height, width=width)
    return np.ascontiguousarray(frame[::-1])


class RobomimicEnv(gym.Env):
    """A RoboMimic task as a gymnasium env (see the module docstring for the observation layout)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        cameras: tuple[str, ...] = ("agentview",),
        observation_height: int = 480,
        observation_width: int = 640,
        environment_state: bool = False,
        render_mode: str = "rgb_array",
        visualization_camera: str = "agentview",
        visualization_height: int = 480,
        visualization_width: int = 640,
    ):
        super().__init__()
        # A task name ("tool_hang") or a robosuite env name ("ToolHang"); the error lists the gym ids.
        self.task_spec = find_task(task) or task_for_gym_id(task)
        if self.task_spec.env_type != "robomimic":
            raise ValueError(f"the robomimic env simulates RoboMimic tasks, not {task!r}")
        # LeRobot's env check reads `task` and `task_description` from every env.
        self.task = self.task_spec.name
        self.task_description = self.task_spec.instruction
        self.cameras = tuple(cameras)
        self.observation_height, self.observation_width = observation_height, observation_width
        self.with_environment_state = environment_state
        self.render_mode = render_mode
        self.visualization_camera = visualization_camera
        self.visualization_height, self.visualization_width = visualization_height, visualization_width
        self._env = make_robosuite_env(self.task_spec, offscreen=True)
        image_space = spaces.Box(0, 255, (observation_height, observation_width, 3), dtype=np.uint8)
        observation_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (self.task_spec.state_size,), dtype=np.float64)
        }
        if self.cameras:
            observation_spaces["pixels"] = spaces.Dict({camera: image_space for camera in self.cameras})
        if environment_state:
            observation_spaces["environment_state"] = spaces.Box(
                -np.inf, np.inf, (self.task_spec.env_state_size,), dtype=np.float64
            )
        self.observation_space = spaces.Dict(observation_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, (self.task_spec.action_size,), dtype=np.float32)

    def _observation(self) -> dict:
        agent_pos, env_state = low_dim(self._env, self.task_spec)
        observation: dict = {"agent_pos": agent_pos}
        if self.cameras:
            observation["pixels"] = {
                camera: render(self._env, camera, self.observation_height, self.observation_width)
                for camera in self.cameras
            }
        if self.with_environment_state:
            observation["environment_state"] = env_state
        return observation

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            # robosuite's object placement and joint noise draw from NumPy's global generator.
            np.random.seed(seed)
        reset(self._env)
        return self._observation(), {"is_success": False}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.task_spec.action_size,):
            raise ValueError(
                f"{self.task_spec.gym_id} actions are ({self.task_spec.action_size},), got {action.shape}"
            )
        _, reward, _, _ = self._env.step(action)
        success = bool(self._env._check_success())
        return self._observation(), float(reward), success, False, {"is_success": success}

    def render(self):
        """The visualization camera at the visualization size (eval videos)."""
        return render(
            self._env, self.visualization_camera, self.visualization_height, self.visualization_width
        )

    def close(self):
        close(self._env)


# Importing this module makes `gym.make("lerobot_meat/<gym id>")` work without going through a config.
register_gym_envs()
