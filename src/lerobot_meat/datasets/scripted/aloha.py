"""Scripted bimanual ALOHA policies in end-effector space: waypoints for the midpoint between each arm's two
fingers, planned from the objects' poses (pure geometry: numpy and scipy, no simulator).

`aloha_episode` runs a script in gym-aloha's simulations and turns it into the (T, 14) joint-space actions
that `aloha_recorder` records, the way ALOHA's scripted datasets were made. Each script closes its loop on one
of the two simulations (`ScriptedPolicy.feedback`).

Geometry used throughout (world frame, metres): the table top is z = 0, the right arm works at x > 0, the left
at x < 0, both arms' grippers start at y = 0.5 pointing toward the centre. A mocap quaternion rotates the
gripper in the world frame relative to its start orientation.
"""

import abc
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_meat.tasks import get_task

ARMS = ("left", "right")
FEEDBACK_SOURCES = ("end_effector", "joint")
IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # (w, x, y, z), as MuJoCo's mocap_quat
# Mocap positions at the start pose (gym-aloha's `initialize_robots`).
START_MOCAP = {
    "left": np.array([-0.31718881, 0.5, 0.29525084]),
    "right": np.array([0.31718881, 0.5, 0.29525084]),
}
# Shoulder (waist axis) positions in the xy plane, where each arm's reach is centred.
SHOULDER_XY = {"left": np.array([-0.469, 0.5]), "right": np.array([0.469, 0.5])}
# Finger midpoint relative to the mocap body at the start orientation, measured in this simulator.
FINGER_OFFSET = {"left": np.array([-0.0419, 0.0, 0.0204]), "right": np.array([0.0419, 0.0, 0.0204])}


def quat_about(axis: str, degrees: float) -> np.ndarray:
    """(w, x, y, z) quaternion of a rotation about a world axis ("x", "y" or "z")."""
    x, y, z, w = Rotation.from_euler(axis, degrees, degrees=True).as_quat()
    return np.array([w, x, y, z])


def quat_wxyz(rotation: Rotation) -> np.ndarray:
    """(w, x, y, z) quaternion of a scipy rotation."""
    return np.roll(rotation.as_quat(), 1)


def rotation_matrix(quat: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.roll(quat, -1)).as_matrix()


@dataclass
class Waypoint:
    """Arm target at a control step: finger midpoint (3,), gripper orientation (w, x, y, z), gripper 0..1."""

    step: float
    fingers: np.ndarray
    quat: np.ndarray
    gripper: float  # 0 closed, 1 open


@dataclass
class ArmPlan:
    """Piecewise-linear interpolation between waypoints (quaternions are lerped and renormalized)."""

    waypoints: list[Waypoint]

    def at(self, step: float) -> Waypoint:
        points = self.waypoints
        if step <= points[0].step:
            return points[0]
        for start, end in zip(points[:-1], points[1:], strict=True):
            if step <= end.step:
                a = (step - start.step) / max(end.step - start.step, 1e-9)
                quat = (1 - a) * start.quat + a * end.quat
                return Waypoint(
                    step,
                    (1 - a) * start.fingers + a * end.fingers,
                    quat / np.linalg.norm(quat),
                    (1 - a) * start.gripper + a * end.gripper,
                )
        return points[-1]


class EndEffectorTracker:
    """Turns finger-midpoint targets into mocap commands.

    The mocap weld is soft, the arms sag under gravity and contact, and the joint-space env's position servos
    lag, so an integral term on the finger-midpoint error measured in the simulation the script watches is
    added to the commanded position (clipped, so a blocked finger cannot wind it up).

    While the wrist is nearly straight the forearm-roll and wrist-rotate axes are almost collinear, so the
    weld lets those two joints drift in opposite directions (seen: +3.4 / -3.2 rad) until one reaches its
    limit and the gripper can no longer pitch as asked. A weak spring (`roll_stiffness` N m/rad,
    `roll_damping` N m s/rad) pulls the forearm roll toward 0: a bias in the arm's redundant direction only,
    the weld still sets the pose.
    """

    def __init__(
        self, gain: float = 0.05, clip: float = 0.06, roll_stiffness: float = 3.0, roll_damping: float = 0.1
    ):
        self.gain = gain
        self.clip = clip
        self.roll_stiffness = roll_stiffness
        self.roll_damping = roll_damping
        self.integral = {arm: np.zeros(3) for arm in ARMS}

    @staticmethod
    def finger_midpoint(physics, arm: str) -> np.ndarray:
        names = (f"vx300s_{arm}/10_left_gripper_finger", f"vx300s_{arm}/10_right_gripper_finger")
        return (physics.named.data.geom_xpos[names[0]] + physics.named.data.geom_xpos[names[1]]) / 2

    def command(self, ik_physics, measured_physics, arm: str, target: Waypoint) -> np.ndarray:
        """(8,) mocap command for one arm of `ik_physics` (the end-effector model): position (3), quaternion
        (4), gripper (1). The integral term corrects for where the fingers of `measured_physics` (either
        simulation, see `ScriptedPolicy.feedback`) really are. Also sets the forearm-roll spring torque on
        `ik_physics` for the coming step."""
        roll = f"vx300s_{arm}/forearm_roll"
        data = ik_physics.named.data
        data.qfrc_applied[roll] = -self.roll_stiffness * data.qpos[roll] - self.roll_damping * data.qvel[roll]
        error = target.fingers - self.finger_midpoint(measured_physics, arm)
        self.integral[arm] = np.clip(self.integral[arm] + self.gain * error, -self.clip, self.clip)
        mocap = target.fingers - rotation_matrix(target.quat) @ FINGER_OFFSET[arm] + self.integral[arm]
        return np.concatenate([mocap, target.quat, [target.gripper]])


class ScriptedPolicy(abc.ABC):
    """A scripted bimanual policy: waypoints for both arms planned from the objects' poses.

    Times are in steps of the nominal episode length (Table 9 of the paper); `run_scripted_episode` rescales
    them when another length is asked for.
    """

    task: str
    phase_ends: tuple[int, ...]  # last step of each of the task's phases (`TaskSpec.phase_names`), in order
    # Which simulation the closed-loop hooks read: "end_effector" (the mocap model that serves as the inverse
    # kinematics, objects included) or "joint" (the joint-space env that executes and is recorded).
    feedback: Literal["end_effector", "joint"] = "end_effector"

    def __init__(self):
        self.plans: dict[str, ArmPlan] = {}

    @abc.abstractmethod
    def plan(self, env_state: np.ndarray) -> None:
        """Set `self.plans` from the objects' initial poses (env_state as gym-aloha reports it)."""

    def replan(self, step: int, env_state: np.ndarray) -> None:  # noqa: B027 - optional hook
        """Adjust the plans at `step` from the objects' current poses (closed-loop scripts)."""

    @property
    def nominal_length(self) -> int:
        return get_task(self.task).demo_length

    @property
    def phases(self) -> tuple[tuple[str, int], ...]:
        """(name, last step of the phase), in order."""
        return tuple(zip(get_task(self.task).phase_names, self.phase_ends, strict=True))

    def phase(self, step: float) -> str:
        for name, last_step in self.phases:
            if step <= last_step:
                return name
        return self.phases[-1][0]

    @property
    def phase_names(self) -> list[str]:
        return [name for name, _ in self.phases]


class TransferCubeScript(ScriptedPolicy):
    """Right arm picks the cube and lifts it to the centre; the left arm takes it over; the right lets go.

    The right gripper picks with its fingers tilted 60 degrees down from horizontal (they close on the cube's
    y faces); the left gripper is rolled 90 degrees about x so its fingers close on the cube's top and bottom
    faces from the -x side and do not collide with the right fingers. The left's approach is aimed at where
    the cube actually is once the right arm has settled at the meeting point.
    """

    task = "transfer_cube"
    phase_ends = (130, 160, 250, 335, 400)

    cube_half_size = 0.02
    meet = np.array([0.0, 0.5, 0.25])
    pick_height = 0.025  # finger midpoint above the cube centre when closing
    left_offset = np.array([-0.03, 0.0, 0.01])  # left finger midpoint relative to the cube at the handoff
    left_start, left_closed, right_open = 250, 290, 320

    def __init__(self):
        super().__init__()
        self.right_quat = quat_about("y", -60)
        self.left_quat = quat_about("x", 90)

    def plan(self, env_state: np.ndarray) -> None:
        cube = env_state[:3].copy()
        cube[2] = self.cube_half_size  # resting on the table
        grasp = cube + [0, 0, self.pick_height]
        rq, meet = self.right_quat, self.meet
        start = {arm: START_MOCAP[arm] + FINGER_OFFSET[arm] for arm in ARMS}
        away = meet + [0.1, 0, 0.05]
        self.plans["right"] = ArmPlan(
            [
                Waypoint(0, start["right"], IDENTITY_QUAT, 0),
                Waypoint(90, cube + [0, 0, 0.08], rq, 1),
                Waypoint(130, grasp, rq, 1),
                Waypoint(150, grasp, rq, 0),
                Waypoint(160, grasp, rq, 0),
                Waypoint(220, meet, rq, 0),
                Waypoint(self.right_open, meet, rq, 0),
                Waypoint(self.right_open + 15, meet, rq, 1),
                Waypoint(self.right_open + 60, away, rq, 1),
            ]
        )
        self._plan_left(pre_handoff=meet + [-0.12, 0, 0], handoff=meet + self.left_offset)
        self._handoff_aimed = False

    def _plan_left(self, pre_handoff: np.ndarray, handoff: np.ndarray) -> None:
        lq = self.left_quat
        start = START_MOCAP["left"] + FINGER_OFFSET["left"]
        self.plans["left"] = ArmPlan(
            [
                Waypoint(0, start, IDENTITY_QUAT, 0),
                Waypoint(150, pre_handoff, lq, 1),
                Waypoint(self.left_start, pre_handoff, lq, 1),
                Waypoint(self.left_closed, handoff, lq, 1),
                Waypoint(self.left_closed + 20, handoff, lq, 0),
                Waypoint(self.right_open + 15, handoff, lq, 0),
                Waypoint(self.right_open + 60, handoff - [0.08, 0, 0], lq, 0),
            ]
        )

    def replan(self, step: int, env_state: np.ndarray) -> None:
        if step >= self.left_start and not self._handoff_aimed:
            self._plan_left(pre_handoff=self.meet + [-0.12, 0, 0], handoff=env_state[:3] + self.left_offset)
            self._handoff_aimed = True


class InsertionScript(ScriptedPolicy):
    """Right arm picks the peg, left arm the socket; both lift to the centre and the peg is pushed in.

    Each gripper picks tilted `pick_tilt` down and yawed into its arm's natural plane (see `natural_yaw`),
    with the pad tips (not the finger midpoint) centred on the object. The pads then hold the object nearly
    rigidly in the gripper's frame, so the grippers keep the pick tilt while transporting (the objects stay
    level); the peg's weak torsional friction (0.005 m) lets it pitch a little, which `level_gain` feeds
    back. The insertion is closed-loop on the objects' poses: the right arm moves so the peg tip follows a
    point on the socket's axis, and only advances into the socket while the tip is within `tolerance` of it.
    """

    task = "insertion"
    # Millimetre insertion does not survive the small differences between the two simulations (measured:
    # 40/50 replayed successes when closing the loop on the mocap model, with 49/50 there, at an intermediate
    # tuning), so the loop is closed on the joint-space env itself.
    feedback = "joint"
    transport_end, align_end = 240, 300  # steps: the objects reach the meeting point; insertion may start
    phase_ends = (130, 160, transport_end, align_end, 500)

    socket_meet = np.array([-0.1, 0.5, 0.12])
    peg_half_length = socket_half_length = 0.06
    standoff = 0.045  # peg tip distance outside the socket mouth while aligning
    insert_depth = 0.05  # how far the tip goes past the mouth (the pin starts 0.02 inside)
    # Finger midpoint relative to the object's centre when closing, (x, z). With the gripper tilted 60 degrees
    # down, the pad tips sit 0.053 below and 0.03 in front of the midpoint: these put the tips ~8 mm above the
    # table (pads dragging on the table stall the fingers' closing) and centre the pads' overlap on the object
    # (the midpoint stays 0.03 on the arm's own side: +x for the right arm, -x for the left).
    pick_offset = {"right": np.array([0.03, 0.0, 0.05]), "left": np.array([-0.03, 0.0, 0.04])}
    pick_tilt = 60  # degrees the fingers point below horizontal when picking
    level_gain = 0.03  # degrees of gripper pitch per degree of object pitch per step
    tolerance = 0.007  # the socket leaves 8 mm of clearance around the peg
    insert_speed = 0.001  # metres per step
    object_gain = 0.05

    def __init__(self):
        super().__init__()
        self.depth = self.standoff
        self.correction = np.zeros(3)

    @staticmethod
    def natural_yaw(arm: str, target: np.ndarray) -> float:
        """Yaw (degrees about z) of the vertical plane through the arm's shoulder and `target`.

        The arm's waist turns the gripper into that plane and the soft mocap weld barely yaws it back, so the
        script asks for this yaw instead of fighting it: the pads then land where they are aimed.
        """
        dx, dy = target[:2] - SHOULDER_XY[arm]
        if arm == "right":  # the right gripper points along -x at yaw 0
            dx, dy = -dx, -dy
        return float(np.degrees(np.arctan2(dy, dx)))

    def plan(self, env_state: np.ndarray) -> None:
        peg, socket = env_state[:3].copy(), env_state[7:10].copy()
        peg[2], socket[2] = 0.01, 0.022  # resting heights
        peg_meet = self.socket_meet + [self.peg_half_length + self.socket_half_length + self.standoff, 0, 0]
        for arm, obj, obj_meet in (("right", peg, peg_meet), ("left", socket, self.socket_meet)):
            yaw = Rotation.from_euler("z", self.natural_yaw(arm, obj), degrees=True)
            down = self.pick_tilt if arm == "left" else -self.pick_tilt  # both arms tilt their fingers down
            tilt = Rotation.from_euler("y", down, degrees=True)
            pick = quat_wxyz(yaw * tilt)
            # The pads hold the object rigidly in the gripper's frame, so keeping the pick tilt (without the
            # yaw: both arms meet in front of their shoulders) keeps the object level and at pick_offset.
            level = quat_wxyz(tilt)
            meet = obj_meet + self.pick_offset[arm]
            start = START_MOCAP[arm] + FINGER_OFFSET[arm]
            grasp = obj + yaw.apply(self.pick_offset[arm])
            self.plans[arm] = ArmPlan(
                [
                    Waypoint(0, start, IDENTITY_QUAT, 0),
                    Waypoint(90, grasp + [0, 0, 0.04], pick, 1),
                    Waypoint(130, grasp, pick, 1),
                    Waypoint(150, grasp, pick, 0),
                    Waypoint(160, grasp, pick, 0),
                    Waypoint(self.transport_end, meet, level, 0),
                ]
            )
        self.depth = self.standoff
        self.correction = np.zeros(3)
        self._meet = {arm: self.plans[arm].waypoints[-1] for arm in ARMS}
        self.pitch = {"left": self.pick_tilt, "right": -self.pick_tilt}

    def replan(self, step: int, env_state: np.ndarray) -> None:
        if step < self.transport_end:
            return
        peg_rot = Rotation.from_quat(np.roll(env_state[3:7], -1))
        socket_rot = Rotation.from_quat(np.roll(env_state[10:14], -1))
        # Level each object by pitching its gripper against the object's own pitch (about y).
        for arm, rot in (("right", peg_rot), ("left", socket_rot)):
            axis_x, _, axis_z = rot.apply([1.0, 0, 0])
            object_pitch = np.degrees(np.arctan2(-axis_z, axis_x))  # rotation about +y that tilts it
            self.pitch[arm] = float(np.clip(self.pitch[arm] - self.level_gain * object_pitch, -80, 80))
        tip = env_state[:3] + peg_rot.apply([-self.peg_half_length, 0, 0])
        mouth = env_state[7:10] + socket_rot.apply([self.socket_half_length, 0, 0])
        axis = socket_rot.apply([1.0, 0, 0])
        offset = tip - mouth
        lateral = offset - axis * np.dot(offset, axis)
        if step >= self.align_end and np.abs(lateral).max() < self.tolerance:
            self.depth = max(self.depth - self.insert_speed, -self.insert_depth)
        error = mouth + axis * self.depth - tip
        self.correction = np.clip(self.correction + self.object_gain * error, -0.15, 0.15)
        for arm in ARMS:
            meet = self._meet[arm]
            fingers = meet.fingers + (self.correction if arm == "right" else 0)
            moved = Waypoint(meet.step, fingers, quat_about("y", self.pitch[arm]), meet.gripper)
            self.plans[arm] = ArmPlan([*self.plans[arm].waypoints[:-1], moved])


SCRIPTS: dict[str, type[ScriptedPolicy]] = {"transfer_cube": TransferCubeScript, "insertion": InsertionScript}
