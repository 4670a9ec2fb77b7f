"""Table 4's stages of the Chopsticks task, detected from the simulator's state, and Fig. 12's efforts.

The paper's definitions (section 5.2): *locate* the gripper is positioned over a chopstick, *lift* the
chopstick is grasped (off the table, in the gripper), *put* it is in the cup; all three for each of the two
chopsticks in order: stages 1..3 for the chopstick the arm takes first, 4..6 for the other
(`lite6_chopsticks`'s stage names).
Efforts (Fig. 12): each closing of the gripper while an object is not yet in the cup is one attempt at it; an
object's efforts are the attempts until it is put, FAIL (`MAX_EFFORTS + 1`) when it is not put; the second
object counts only once the first is in the cup.

Pure numpy on a `SceneState`-like object (light: no simulator import).
"""

from dataclasses import dataclass, field

import numpy as np

from lerobot_meat.evaluation.trials import MAX_EFFORTS

# Locate: the tool centre point within this distance of the rod's axis, horizontally and vertically (metres).
LOCATE_XY = 0.02
LOCATE_Z = 0.04
# Lift: the rod's lower end this far above the table.
LIFT_HEIGHT = 0.03


@dataclass(frozen=True)
class CupGeometry:
    """The cup as stage detection sees it: floor centre (3,), inner radius and wall height (metres)."""

    floor: np.ndarray
    inner_radius: float
    height: float


def _closest_on_axis(ends: np.ndarray, point: np.ndarray) -> np.ndarray:
    a, b = ends
    t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return a + t * (b - a)


def located(state, rod: int, table_height: float) -> bool:
    """The tool centre point is over rod `rod`, down at grasp height (and the rod is on the table)."""
    ends = state.rod_ends[rod]
    nearest = _closest_on_axis(ends, state.tcp)
    on_table = ends[:, 2].min() < table_height + LIFT_HEIGHT
    horizontal = np.linalg.norm((state.tcp - nearest)[:2])
    return bool(on_table and horizontal < LOCATE_XY and abs(state.tcp[2] - nearest[2]) < LOCATE_Z)


def lifted(state, rod: int, table_height: float) -> bool:
    """Rod `rod` is off the table and between both fingers."""
    return bool(state.rod_ends[rod, :, 2].min() > table_height + LIFT_HEIGHT and state.rod_in_fingers[rod])


def in_cup(state, rod: int, cup: CupGeometry) -> bool:
    """Rod `rod`'s lower end is inside the cup and the fingers have let go of it."""
    lower = state.rod_ends[rod][np.argmin(state.rod_ends[rod, :, 2])]
    inside = (
        np.linalg.norm((lower - cup.floor)[:2]) < cup.inner_radius and lower[2] < cup.floor[2] + cup.height
    )
    return bool(inside and not state.rod_in_fingers[rod])


@dataclass
class ChopsticksProgress:
    """The stage reached (0..6) and the efforts per object, updated one control tick at a time."""

    table_height: float
    cup: CupGeometry
    stage: int = 0
    efforts: list[int] = field(default_factory=lambda: [0])
    first: int | None = None  # the rod taken first
    _closed: bool = False

    def update(self, state) -> int:
        """Fold in one simulator state; returns the stage reached so far."""
        done = 0 if self.stage < 3 else 1  # objects already in the cup
        if done == 2 or self.stage == 6:
            return self.stage
        closing = state.closure > 0.5 and not self._closed
        self._closed = state.closure > 0.5
        if closing and len(self.efforts) == done + 1:
            self.efforts[done] += 1
        candidates = [r for r in range(len(state.rod_ends)) if r != self.first or done == 0]
        base = 3 * done
        for rod in candidates:
            if in_cup(state, rod, self.cup):
                self.stage = base + 3
            elif lifted(state, rod, self.table_height):
                self.stage = max(self.stage, base + 2)
            elif located(state, rod, self.table_height):
                self.stage = max(self.stage, base + 1)
            if self.stage == base + 3:
                if done == 0:
                    self.first = rod
                    self.efforts[0] = max(self.efforts[0], 1)
                    self.efforts.append(0)
                else:
                    self.efforts[1] = max(self.efforts[1], 1)
                break
        return self.stage

    def final_efforts(self) -> list[int]:
        """Efforts per attempted object, FAIL (`MAX_EFFORTS + 1`) where it was not put or took too many."""
        result = []
        for index, count in enumerate(self.efforts):
            put = self.stage >= 3 * (index + 1)
            if count == 0 and not put:
                continue  # never attempted
            result.append(count if put and count <= MAX_EFFORTS else MAX_EFFORTS + 1)
        return result
