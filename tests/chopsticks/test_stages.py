"""Table 4's stages and Fig. 12's efforts on hand-set simulator states (built, no simulator)."""

from types import SimpleNamespace

import numpy as np

from lerobot_meat.chopsticks.stages import ChopsticksProgress, CupGeometry
from lerobot_meat.evaluation.trials import MAX_EFFORTS

TABLE = 0.75
CUP = CupGeometry(floor=np.array([0.3, -0.17, TABLE + 0.006]), inner_radius=0.05, height=0.1)
ON_TABLE = [np.array([[0.2, 0.05, TABLE + 0.005], [0.4, 0.05, TABLE + 0.005]]),
            np.array([[0.2, 0.15, TABLE + 0.005], [0.4, 0.15, TABLE + 0.005]])]  # fmt: skip
IN_CUP = np.array([[0.3, -0.17, TABLE + 0.01], [0.3, -0.25, TABLE + 0.19]])
LIFTED = np.array([[0.2, 0.05, TABLE + 0.15], [0.4, 0.05, TABLE + 0.15]])


def state(rods, tcp=(0.3, 0.0, 1.1), closure=0.0, in_fingers=(False, False)):
    return SimpleNamespace(
        rod_ends=np.asarray(rods), tcp=np.asarray(tcp), closure=closure, rod_in_fingers=np.asarray(in_fingers)
    )


def test_nothing_happens_at_home():
    progress = ChopsticksProgress(TABLE, CUP)
    assert progress.update(state(ON_TABLE)) == 0
    assert progress.final_efforts() == []


def test_locate_lift_put_in_order_for_both_rods_with_one_effort_each():
    progress = ChopsticksProgress(TABLE, CUP)
    over_rod_2 = (0.3, 0.15, TABLE + 0.012)
    assert progress.update(state(ON_TABLE, tcp=over_rod_2)) == 1  # the arm took rod 2 first
    assert progress.update(state(ON_TABLE, tcp=over_rod_2, closure=0.9, in_fingers=(False, True))) == 1
    assert progress.update(state([ON_TABLE[0], LIFTED], closure=0.9, in_fingers=(False, True))) == 2
    # Rod above the cup, still in the gripper: not put yet.
    above = np.array([[0.3, -0.17, TABLE + 0.15], [0.3, -0.17, TABLE + 0.35]])
    assert progress.update(state([ON_TABLE[0], above], closure=0.9, in_fingers=(False, True))) == 2
    assert progress.update(state([ON_TABLE[0], IN_CUP])) == 3
    # The rod already in the cup does not count again; the other one does.
    assert progress.update(state([ON_TABLE[0], IN_CUP], tcp=(0.3, 0.05, TABLE + 0.012))) == 4
    assert progress.update(state([LIFTED, IN_CUP], closure=0.9, in_fingers=(True, False))) == 5
    assert progress.update(state([IN_CUP + [0, 0.01, 0], IN_CUP])) == 6
    assert progress.final_efforts() == [1, 1]


def test_a_rod_lying_on_the_cup_rim_outside_is_not_put():
    outside = np.array([[0.3, -0.3, TABLE + 0.005], [0.3, -0.17, TABLE + 0.1]])
    progress = ChopsticksProgress(TABLE, CUP)
    assert progress.update(state([outside, ON_TABLE[1]])) == 0


def test_regrasps_count_as_efforts_and_too_many_fail():
    progress = ChopsticksProgress(TABLE, CUP)
    for _ in range(2):  # two closings that miss, then a third that works
        progress.update(state(ON_TABLE, closure=1.0))
        progress.update(state(ON_TABLE, closure=0.0))
    progress.update(state([LIFTED, ON_TABLE[1]], closure=0.9, in_fingers=(True, False)))
    progress.update(state([IN_CUP, ON_TABLE[1]]))
    for _ in range(MAX_EFFORTS + 1):
        progress.update(state([IN_CUP, ON_TABLE[1]], closure=1.0))
        progress.update(state([IN_CUP, ON_TABLE[1]], closure=0.0))
    assert progress.stage == 3
    assert progress.final_efforts() == [3, MAX_EFFORTS + 1]
