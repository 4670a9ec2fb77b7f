"""The simulated Lite 6: joints and limits, the composable scene, cameras rendered at the size asked."""

import numpy as np
import pytest

from lerobot_meat.robots.lite6.arm import HOME, JOINT_LIMITS, JOINTS
from lerobot_meat.robots.lite6.mjcf import SceneObject
from lerobot_meat.robots.lite6.sim import Lite6Sim, scripted_trajectory


def test_the_model_has_the_lite6_joints_limits_and_home_pose():
    sim = Lite6Sim(scene=False)
    for name, (lower, upper) in zip(JOINTS, JOINT_LIMITS, strict=True):
        assert sim.model.joint(name).range == pytest.approx([lower, upper], abs=1e-5)
    assert sim.joints() == pytest.approx(HOME)
    assert sim.model.nu == 8  # 6 joints + 2 fingers, position actuators


def test_a_scene_object_is_added_without_touching_the_arm_and_only_asked_cameras_render():
    cup = SceneObject(body='<body name="cup" pos="0.3 0 0.8"><geom type="cylinder" size="0.03 0.04"/></body>')
    sim = Lite6Sim(image_sizes={"front": (24, 40)}, objects=[cup])
    assert sim.model.body("cup").id > 0 and sim.model.body("link6").id > 0
    frame = sim.render("front")
    assert frame.shape == (24, 40, 3) and frame.dtype == np.uint8 and frame.std() > 1
    with pytest.raises(ValueError, match="not requested"):
        sim.render("side")
    with pytest.raises(ValueError, match="cameras"):
        Lite6Sim(image_sizes={"top": (24, 40)})


def test_the_arm_reaches_a_target_and_the_gripper_closes():
    sim = Lite6Sim(scene=True)
    target = np.asarray(HOME) + 0.2
    sim.set_joint_targets(target)
    sim.set_gripper(True)
    for _ in range(400):  # 0.8 s of physics
        sim.mujoco.mj_step(sim.model, sim.data)
    assert np.abs(sim.joints() - target).max() < 0.01
    assert sim.finger_closure() > 0.9


def test_the_scripted_leader_motion_starts_at_home_and_stays_within_the_limits():
    trajectory = scripted_trajectory(duration_s=10, fps=20)
    assert trajectory.shape == (201, 7)
    assert trajectory[0, :6] == pytest.approx(HOME)
    lower, upper = np.asarray(JOINT_LIMITS).T
    assert (trajectory[:, :6] > lower).all() and (trajectory[:, :6] < upper).all()
    assert set(np.unique(trajectory[:, 6])) == {0.0, 1.0}
    assert np.abs(np.diff(trajectory[:, :6], axis=0)).max() < 0.1  # smooth at 20 Hz
