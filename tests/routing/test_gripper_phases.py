"""`lerobot_meat.routing.gripper_phases`: a frame's phase is the number of open/close switches before it."""

import numpy as np
import pytest

from lerobot_meat.routing.gripper_phases import gripper_cycle_names, gripper_cycle_phases, gripper_index


def test_two_grasps_give_reach_and_hold_phases_for_each_object_then_the_time_after():
    closure = np.array([0, 0, 0.2, 1, 1, 0.9, 0, 0, 1, 1, 0, 0], dtype=float)
    phases = gripper_cycle_phases(closure)
    np.testing.assert_array_equal(phases, [0, 0, 0, 1, 1, 1, 2, 2, 3, 3, 4, 4])
    assert gripper_cycle_names(5) == ["reach_1", "hold_1", "reach_2", "hold_2", "reach_3"]


def test_a_gripper_closed_from_the_first_frame_starts_in_hold_and_the_threshold_decides_closed():
    np.testing.assert_array_equal(gripper_cycle_phases(np.array([1.0, 1.0, 0.0])), [1, 1, 2])
    np.testing.assert_array_equal(gripper_cycle_phases(np.array([0.0, 0.6, 0.0]), threshold=0.7), [0, 0, 0])
    assert gripper_cycle_phases(np.array([])).shape == (0,)


def test_the_gripper_is_found_by_name_in_the_state_or_the_error_names_what_is_there():
    assert gripper_index(["joint1.pos", "gripper.pos", "rod_1.end0_x.pos"]) == 1
    with pytest.raises(ValueError, match=r"gripper.pos.*observation.state.*\['x', 'y'\]"):
        gripper_index(["x", "y"])
