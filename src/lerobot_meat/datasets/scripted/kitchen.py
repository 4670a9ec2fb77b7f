"""Scripted Franka Kitchen demonstrations: D4RL's kitchen subtasks in sequence by Jacobian IK.

The kitchen's action is 9 joint velocities. Each subtask is a short list of waypoints of a tool point between
the fingers (position, orientation about the approach axis, gripper open or closed); every control step the
script computes the velocity that moves the tool point toward the next waypoint by damped least squares on
MuJoCo's own Jacobian of that point (`mj_jac`), capped to the arm's step. Waypoints are placed from the
objects' sites and joint anchors in the model, so they follow the model rather than numbers in this file.

Scripted subtasks (`SCRIPTED_SUBTASKS`): microwave, kettle, bottom burner, light switch and slide cabinet, so
both of D4RL's task sets run: "complete" (microwave, kettle, light switch, slide cabinet) and "partial" /
"mixed" (microwave, kettle, bottom burner, light switch). The subtasks run in the episode's order; the
phase of a frame is the subtask being worked on, and a subtask's phase ends at the step the env reports it
completed.
"""

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from lerobot_meat.envs.franka_kitchen import FrankaKitchenEnv
from lerobot_meat.extras import missing_extra

try:
    import mujoco
except ImportError as error:
    raise missing_extra("kitchen", error) from error

ARM = slice(0, 7)
# The env scales an action of 1 to this joint velocity (rad/s or m/s); its step is 0.08 s.
ACTION_SCALE = 2.0
DT = 0.08
# The tool point: this far along the hand's approach axis from the `end_effector` site (between the pads).
TOOL_OFFSET = 0.035
MAX_TURN = 2.0  # rad/s of the hand about its approach axis
DAMPING = 1e-3
OPEN, CLOSED = 1.0, -1.0
GRASP_DEPTH = 0.01  # m the tool point goes past a handle's axis, so that the pads close around it
KETTLE_HALF_DEPTH = 0.122  # m, its body from its centre to its back (the model's box)
KETTLE_PUSH_HEIGHT = 0.06  # m above its base
KETTLE_CARRY = 0.3  # m toward +y (its goal is 0.4 m away; success is within 0.3 of it)
KNOB_TURN = 1.4  # rad of the hand about its approach axis; the burner is on past ~0.6 rad of its knob
LIMIT_MARGIN = 0.05  # rad kept from the joint limits the env clips its position targets to
# The slide cabinet's door is done within 0.3 of its goal opening (0.37 m); pulled this far it has a margin.
SLIDE_PULL = 0.25  # m along the door's axis
SCRIPTED_SUBTASKS = ("microwave", "kettle", "bottom burner", "light switch", "slide cabinet")


@dataclass(frozen=True)
class Waypoint:
    """A tool-point target: position (3,) in the world, the hand's roll about its approach axis (rad, from
    the initial hand orientation), the gripper command, and how long at most to try reaching it (steps)."""

    position: np.ndarray | None
    roll: float = 0.0
    gripper: float = OPEN
    max_steps: int = 30
    tolerance: float = 0.01  # m
    hold: int = 0  # steps to stay once reached (the gripper closing, a knob settling)
    speed: float = 0.5  # m/s of the tool point toward it
    offset: np.ndarray | None = None  # with `position` None: this far from where the tool point is then
    until_complete: bool = False  # skipped once the env reports the subtask completed


@dataclass
class ScriptedKitchenEpisode:
    """One scripted episode: per step the observation, the action (9,), the phase index and the completions.

    Attributes:
        observations: `FrankaKitchenEnv` observations, one per action (before it).
        actions: (T, 9) float32.
        phases: (T,) int64, index into the episode's tasks of the subtask being worked on (the first one not
            completed yet).
        completed: Subtasks completed, in order of completion.
        completion_steps: The step (index into `actions`) whose action completed each of `completed`.
        success: Every subtask completed.
    """

    seed: int
    observations: list[dict] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    phases: list[int] = field(default_factory=list)
    completed: list[str] = field(default_factory=list)
    completion_steps: list[int] = field(default_factory=list)
    success: bool = False


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    rotation = np.zeros(9)
    quaternion = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quaternion, axis, angle)
    mujoco.mju_quat2Mat(rotation, quaternion)
    return rotation.reshape(3, 3)


class KitchenScript:
    """The waypoint controller and the scripted subtasks' waypoints, for one env."""

    def __init__(self, env: FrankaKitchenEnv):
        self.env = env
        self.model, self.data = env.model, env.data
        self.hand = self.model.site("end_effector")
        self.body = int(self.model.site_bodyid[self.hand.id])  # mj_jac wants an int, not a 1-element array
        self.initial_rotation: np.ndarray | None = None
        self.limits = env.position_limits()[ARM]

    # ----- the controller

    def tool_point(self) -> np.ndarray:
        site = self.data.site(self.hand.id)
        return site.xpos + TOOL_OFFSET * site.xmat.reshape(3, 3)[:, 2]

    def hand_rotation(self) -> np.ndarray:
        return self.data.site(self.hand.id).xmat.reshape(3, 3)

    def action(self, waypoint: Waypoint) -> np.ndarray:
        """(9,) action moving the tool point toward `waypoint` for one step."""
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        point = self.tool_point()
        mujoco.mj_jac(self.model, self.data, jacp, jacr, point, self.body)
        error = waypoint.position - point
        distance = np.linalg.norm(error)
        step = waypoint.speed * DT
        if distance > step:
            error *= step / distance
        target_rotation = self.initial_rotation @ _rotation_about(np.array([0.0, 0.0, 1.0]), waypoint.roll)
        rotation_error = np.zeros(3)
        quaternion_error = np.zeros(4)
        current, target = np.zeros(4), np.zeros(4)
        mujoco.mju_mat2Quat(current, self.hand_rotation().flatten())
        mujoco.mju_mat2Quat(target, target_rotation.flatten())
        mujoco.mju_negQuat(quaternion_error, current)
        mujoco.mju_mulQuat(quaternion_error, target, quaternion_error)
        mujoco.mju_quat2Vel(rotation_error, quaternion_error, 1.0)
        turn = np.linalg.norm(rotation_error)
        if turn > MAX_TURN * DT:
            rotation_error *= MAX_TURN * DT / turn
        jacobian = np.vstack([jacp[:, ARM], jacr[:, ARM]])
        twist = np.concatenate([error, rotation_error])
        delta = self._solve(jacobian, twist)
        # The arm's position servos settle where their force balances gravity, short of the target: aim
        # past it by that offset (the bias force over the servo gain).
        delta += self.data.qfrc_bias[ARM] / self.model.actuator_gainprm[ARM, 0]
        action = np.zeros(9)
        action[ARM] = delta / DT / ACTION_SCALE
        action[7:] = waypoint.gripper
        return np.clip(action, -1.0, 1.0)

    def _solve(self, jacobian: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """(7,) joint step for the (6,) twist; joints that the step would push past their limits are frozen
        and the rest re-solved (the arm starts close to its joint-2 limit)."""
        qpos = self.data.qpos[ARM]
        low, high = self.limits[:, 0] + LIMIT_MARGIN, self.limits[:, 1] - LIMIT_MARGIN
        free = np.ones(7, dtype=bool)
        delta = np.zeros(7)
        for _ in range(3):
            columns = jacobian * free
            delta = columns.T @ np.linalg.solve(columns @ columns.T + DAMPING * np.eye(6), twist)
            blocked = ((qpos + delta < low) & (delta < 0)) | ((qpos + delta > high) & (delta > 0))
            if not blocked.any():
                break
            free &= ~blocked
        return delta

    def reached(self, waypoint: Waypoint) -> bool:
        return bool(np.linalg.norm(waypoint.position - self.tool_point()) < waypoint.tolerance)

    # ----- the subtasks' waypoints, from the model's sites and joints

    def site(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()

    def waypoints(self, task: str) -> list[Waypoint]:
        if task == "microwave":
            return self._microwave()
        if task == "kettle":
            return self._kettle()
        if task == "bottom burner":
            return self._knob("knob2_site")
        if task == "light switch":
            return self._light_switch()
        if task == "slide cabinet":
            return self._slide_cabinet()
        raise ValueError(f"no script for the subtask {task!r}; scripted: {list(SCRIPTED_SUBTASKS)}")

    def _microwave(self) -> list[Waypoint]:
        handle = self.site("microhandle_site")
        joint = self.model.joint("microwave")
        hinge = self.data.xanchor[joint.id].copy()
        radius = handle[:2] - hinge[:2]
        points = [
            Waypoint(handle + [0, -0.12, 0]),
            Waypoint(handle + [0, GRASP_DEPTH, 0], max_steps=20, speed=0.25),
            Waypoint(handle + [0, GRASP_DEPTH, 0], gripper=CLOSED, max_steps=4, tolerance=1.0, hold=4),
        ]
        # Pull the handle along the door's arc (the door opens by negative angles about +z).
        for angle in np.linspace(-0.15, -0.75, 5):
            c, s = np.cos(angle), np.sin(angle)
            rotated = np.array([c * radius[0] - s * radius[1], s * radius[0] + c * radius[1]])
            points.append(Waypoint(np.r_[hinge[:2] + rotated, handle[2]] + [0, GRASP_DEPTH, 0],
                                   gripper=CLOSED, max_steps=12, tolerance=0.015, speed=0.25,
                                   until_complete=True))  # fmt: skip
        points += [
            Waypoint(None, gripper=OPEN, max_steps=4, tolerance=1.0, hold=3),
            Waypoint(None, offset=np.array([0, -0.1, 0]), max_steps=15, tolerance=0.02),
        ]
        return points

    def _kettle(self) -> list[Waypoint]:
        # Pushed along the stove from behind, low on its body: held by its round handle, it swings about it.
        kettle = self.data.qpos[23:26].copy()  # the base of the kettle
        back = kettle + [0, -KETTLE_HALF_DEPTH - 0.02, KETTLE_PUSH_HEIGHT]
        return [
            Waypoint(back + [0, -0.1, 0.12], gripper=CLOSED, max_steps=35),
            Waypoint(back + [0, -0.04, 0], gripper=CLOSED, max_steps=20, speed=0.3),
            Waypoint(
                back + [0, KETTLE_CARRY, 0], gripper=CLOSED, max_steps=40, speed=0.3, until_complete=True
            ),
            # Up before anything else: the handle is above where the hand was.
            Waypoint(None, offset=np.array([0, -0.08, 0.3]), gripper=CLOSED, max_steps=20, tolerance=0.02),
        ]

    def _knob(self, site: str) -> list[Waypoint]:
        knob = self.site(site)
        return [
            Waypoint(knob + [0, -0.12, 0], max_steps=30),
            Waypoint(knob + [0, -0.005, 0], max_steps=20),
            Waypoint(knob + [0, -0.005, 0], gripper=CLOSED, max_steps=4, tolerance=1.0, hold=4),
            Waypoint(knob + [0, -0.005, 0], roll=KNOB_TURN, gripper=CLOSED, max_steps=25, tolerance=0.0),
            Waypoint(knob + [0, -0.005, 0], roll=KNOB_TURN, gripper=OPEN, max_steps=4, tolerance=1.0, hold=3),
            Waypoint(knob + [0, -0.12, 0], max_steps=15),
        ]

    def _light_switch(self) -> list[Waypoint]:
        lever = self.site("light_site")
        return [
            Waypoint(lever + [0.08, -0.12, 0], max_steps=30),
            Waypoint(lever + [0.06, -0.01, 0], max_steps=20),
            Waypoint(lever + [-0.12, -0.01, 0], max_steps=25, until_complete=True),
            Waypoint(lever + [-0.12, -0.12, 0], max_steps=15),
        ]

    def _slide_cabinet(self) -> list[Waypoint]:
        # Grasp the door's vertical bar handle (the fingers close across it), pull it along the door's axis.
        handle = self.site("slide_site")
        joint = self.model.joint("slide_cabinet")
        axis = self.data.xaxis[joint.id].copy()
        grasp = handle + [0, GRASP_DEPTH, 0]
        return [
            # Free space up to the handle: faster than the default (the servos trail the commanded step).
            Waypoint(handle + [0, -0.12, 0], max_steps=30, tolerance=0.02, speed=1.0),
            Waypoint(grasp, max_steps=20, speed=0.4),
            Waypoint(grasp, gripper=CLOSED, max_steps=4, tolerance=1.0, hold=4),
            Waypoint(grasp + SLIDE_PULL * axis, gripper=CLOSED, max_steps=25, tolerance=0.015, speed=0.5),
            Waypoint(None, gripper=OPEN, max_steps=4, tolerance=1.0, hold=3),
            Waypoint(None, offset=np.array([0, -0.1, 0]), max_steps=15, tolerance=0.02),
        ]

    # ----- one episode

    def run(self, seed: int, tasks: tuple[str, ...], episode_length: int) -> ScriptedKitchenEpisode:
        """Reset with `seed` and work through `tasks` in order until they are done or time is up."""
        episode = ScriptedKitchenEpisode(seed=seed)
        observation, info = self.env.reset(seed=seed)
        self.initial_rotation = self.hand_rotation().copy()
        plan = self._plan(tasks)
        for t in range(episode_length):
            try:
                waypoint = next(plan)
            except StopIteration:
                waypoint = Waypoint(self.tool_point())
            action = self.action(waypoint).astype(np.float32)
            episode.observations.append(observation)
            episode.actions.append(action)
            observation, _, terminated, truncated, info = self.env.step(action)
            for task in self.env.completed:
                if task not in episode.completed:
                    episode.completed.append(task)
                    episode.completion_steps.append(t)
            if terminated or truncated:
                break
        episode.success = bool(info["is_success"])
        completions = dict(zip(episode.completed, episode.completion_steps, strict=True))
        episode.phases = subtask_labels(tasks, completions, len(episode.actions))[0].tolist()
        return episode

    def _plan(self, tasks: tuple[str, ...]) -> Iterator[Waypoint]:
        """One waypoint per control step: each subtask's waypoints, each until reached (then held) or timed
        out. The waypoints of a subtask are placed when it starts (objects move during earlier ones)."""
        for task in tasks:
            for waypoint in self.waypoints(task):
                if waypoint.position is None:  # relative to where the previous waypoint left the tool point
                    offset = np.zeros(3) if waypoint.offset is None else waypoint.offset
                    waypoint = replace(waypoint, position=self.tool_point() + offset)
                for _ in range(waypoint.max_steps):
                    if self.reached(waypoint) or (waypoint.until_complete and task in self.env.completed):
                        break
                    yield waypoint
                for _ in range(waypoint.hold):
                    yield waypoint


def subtask_labels(
    tasks: tuple[str, ...], completion_steps: dict[str, int], length: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame phase and stage labels of a Kitchen episode, from the step whose action completed each task.

    Frame t is the observation before action t. Its phase is the index into `tasks` of the first subtask not
    completed before frame t (the last one once all are); its stage is how many of `tasks` were completed
    before frame t. A subtask completed by the action of step s counts from frame s + 1.

    Args:
        completion_steps: subtask -> the step that completed it; subtasks not in it were not completed (and
            subtasks not in `tasks` are ignored).

    Returns:
        phases (length,) int64 and stages (length,) int64.
    """
    steps = np.array([completion_steps.get(task, length) for task in tasks])
    done = steps[None, :] < np.arange(length)[:, None]  # (length, n_tasks): completed before frame t
    phases = np.where(done.all(axis=1), len(tasks) - 1, np.argmin(done, axis=1))
    return phases.astype(np.int64), done.sum(axis=1).astype(np.int64)


def run_scripted_kitchen_episode(
    env: FrankaKitchenEnv, seed: int, episode_length: int = 280
) -> ScriptedKitchenEpisode:
    """One scripted episode of `env`'s tasks (each must have a script) in their order."""
    return KitchenScript(env).run(seed, env.tasks, episode_length)
