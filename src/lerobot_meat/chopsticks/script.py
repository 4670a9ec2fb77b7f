"""A scripted Chopsticks demonstrator: waypoints over each rod and the cup, joint targets by IK.

Per rod: above its middle with the fingers across it, down, close, lift, carry it over the cup while the wrist
turns the tool horizontal (the rod then hangs vertical between the fingers), lower its end into the cup, open,
back away; after both rods, home. Between waypoints the tool moves on a straight line with a minimum-jerk
profile and turns about one axis (slerp); every control tick is solved by IK warm-started from the last, so
the joint targets are smooth at the control rate.
"""

from dataclasses import dataclass

import numpy as np

from lerobot_meat.chopsticks.scene import CUP_HEIGHT, ROD_HALF_LENGTH, SceneState
from lerobot_meat.robots.lite6.arm import HOME
from lerobot_meat.robots.lite6.kinematics import Pose, ToolKinematics, slerp
from lerobot_meat.robots.lite6.mjcf import TABLE_HEIGHT

# Heights of the tool centre point above the table (metres).
HOVER = 0.1
GRASP = 0.012  # the fingertips just above the table, the rod's upper half between the fingers
CARRY = 0.26
# How far the rod's lower end goes below the cup's rim before the fingers open.
INTO_CUP = 0.075
GRASP_LEAN = 0.0
PUT_APPROACH = (0.0, -1.0, 0.0)


@dataclass(frozen=True)
class Waypoint:
    """Reach `pose` in `duration_s` with the gripper `closed` (or not) throughout the segment."""

    pose: Pose
    duration_s: float
    closed: bool


def grasp_rotation(direction: np.ndarray, lean: float = GRASP_LEAN) -> np.ndarray:
    """Tool pointing down, its x axis (the fingers' width) along the rod, so the fingers close across it.

    The tool leans `lean` rad along the rod, away from the base: pointing straight down at the table puts the
    wrist near its singularity (joint 5 near 0), where a small tool turn swings joints 4 and 6 by half a turn.
    """
    x = np.array([direction[0], direction[1], 0.0])
    x = x / np.linalg.norm(x)
    if x[0] < 0:  # the same rod either way round: take the one nearer the home pose's tool x (world +x)
        x = -x
    up = np.array([0.0, 0.0, 1.0])
    z = -np.cos(lean) * up + np.sin(lean) * x
    x = np.cos(lean) * x + np.sin(lean) * up
    return np.column_stack([x, np.cross(z, x), z])


def put_rotation(approach: np.ndarray = PUT_APPROACH) -> np.ndarray:
    """Tool horizontal along `approach`, its x axis down: a rod held at its middle hangs vertical.

    The default approach (world -y: from the rods' side towards the cup) and x down keep the wrist turning the
    short way from the grasp pose; pointing the tool radially outward swings joints 4 and 6 by half a turn.
    """
    z = np.asarray(approach, dtype=np.float64)
    x = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def rod_waypoints(center: np.ndarray, direction: np.ndarray, cup: np.ndarray, first: bool) -> list[Waypoint]:
    """The waypoints that move one rod (centre (3,), axis direction (3,)) from the table into the cup."""
    table = TABLE_HEIGHT
    down = grasp_rotation(direction)
    tilted = put_rotation()
    over = np.array([center[0], center[1], table + HOVER])
    at = np.array([center[0], center[1], table + GRASP])
    above_cup = np.array([cup[0], cup[1], table + CARRY])
    # The rod is held at its middle: its lower end is ROD_HALF_LENGTH below the tool centre point.
    in_cup = np.array([cup[0], cup[1], table + CUP_HEIGHT - INTO_CUP + ROD_HALF_LENGTH])
    back = in_cup - 0.08 * tilted[:, 2] + np.array([0.0, 0.0, 0.03])
    return [
        Waypoint(Pose(over, down), 2.0 if first else 2.2, closed=False),
        Waypoint(Pose(at, down), 1.0, closed=False),
        Waypoint(Pose(at, down), 0.6, closed=True),
        Waypoint(Pose(over + [0, 0, 0.06], down), 1.0, closed=True),
        Waypoint(Pose(above_cup, tilted), 2.2, closed=True),
        Waypoint(Pose(in_cup, tilted), 1.0, closed=True),
        Waypoint(Pose(in_cup, tilted), 0.5, closed=False),
        Waypoint(Pose(back, tilted), 0.8, closed=False),
    ]


def chopsticks_waypoints(state: SceneState) -> list[Waypoint]:
    """Both rods into the cup, the nearer one to the cup first, then home (as a pose: see `trajectory`)."""
    centers = state.rod_ends.mean(axis=1)
    order = np.argsort(np.linalg.norm(centers[:, :2] - state.cup[:2], axis=1))
    waypoints = []
    for rank, rod in enumerate(order):
        direction = state.rod_ends[rod, 1] - state.rod_ends[rod, 0]
        waypoints += rod_waypoints(centers[rod], direction, state.cup, first=rank == 0)
    return waypoints


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def trajectory(
    kinematics: ToolKinematics, waypoints: list[Waypoint], fps: float, start: tuple[float, ...] = HOME
) -> np.ndarray:
    """(T, 7) joint targets + end-effector at `fps` through `waypoints` from `start`, ending back at `start`.

    Raises:
        RuntimeError: a waypoint the arm cannot reach (IK error above 5 mm / 0.05 rad), naming it.
    """
    rows = []
    joints = np.asarray(start, dtype=np.float64)
    pose = kinematics.forward(joints)
    for index, waypoint in enumerate(waypoints):
        steps = max(1, int(round(waypoint.duration_s * fps)))
        for s in _min_jerk(np.arange(1, steps + 1) / steps):
            target = Pose(
                pose.pos + s * (waypoint.pose.pos - pose.pos), slerp(pose.rot, waypoint.pose.rot, s)
            )
            joints, error = kinematics.inverse(target, joints)
            rows.append([*joints, float(waypoint.closed)])
        if error > 5e-3:
            raise RuntimeError(
                f"waypoint {index} ({waypoint.pose.pos.round(3).tolist()}) is out of reach: {error}"
            )
        pose = waypoint.pose
    # Home in joint space: the tool's path does not matter once the rods are in the cup.
    last = np.asarray(rows[-1][:6])
    steps = int(round(2.0 * fps))
    for s in _min_jerk(np.arange(1, steps + 1) / steps):
        rows.append([*(last + s * (np.asarray(start) - last)), 0.0])
    return np.asarray(rows)
