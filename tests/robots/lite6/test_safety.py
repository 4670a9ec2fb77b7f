"""The follower's safety layers on their own: refuse, clip into the workspace, clip per step."""

import numpy as np
import pytest

from lerobot_meat.robots.lite6.arm import HOME, KEYS
from lerobot_meat.robots.lite6.safety import SafetyLimits, UnsafeActionError, parse_action, safe_target


def test_parse_action_returns_radians_and_the_end_effector():
    joints, end_effector = parse_action(dict(zip(KEYS, [*HOME, 1.0], strict=True)))
    assert joints.tolist() == list(HOME) and end_effector == 1.0


def test_infinite_values_are_refused_naming_the_key():
    with pytest.raises(UnsafeActionError, match="joint4.pos"):
        parse_action(dict(zip(KEYS, [*HOME[:3], float("inf"), *HOME[4:], 0.0], strict=True)))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"joint7.pos": 0.0}, r"keys \['joint7.pos'\] that are not the Lite 6 follower's action features"),
        ({"gripper": 1.0}, r"keys \['gripper'\] that are not"),
        ({"joint2.pos": "0.5"}, r"`joint2.pos` must be a number, got str '0.5'"),
        ({"gripper.pos": True}, r"`gripper.pos` must be a number, got bool True"),
        ({"joint1.pos": None}, r"`joint1.pos` must be a number, got NoneType None"),
        ({"joint3.pos": np.array([0.1, 0.2])}, r"`joint3.pos` must be a number, got ndarray"),
        ({"joint6.pos": float("nan")}, r"\['joint6.pos'\] are not finite"),
    ],
)
def test_unknown_keys_and_values_that_are_not_finite_numbers_are_refused_by_name(change, message):
    with pytest.raises(UnsafeActionError, match=message):
        parse_action({**dict(zip(KEYS, [*HOME, 0.0], strict=True)), **change})


def test_numpy_and_torch_scalars_are_numbers():
    import torch

    values = [np.float32(HOME[0]), torch.tensor(HOME[1]), np.array(HOME[2]), *HOME[3:], np.int64(1)]
    joints, end_effector = parse_action(dict(zip(KEYS, values, strict=True)))
    assert joints == pytest.approx(HOME) and end_effector == 1.0


def test_per_joint_step_caps_apply_per_joint():
    limits = SafetyLimits.from_config(None, [0.1, 0.1, 0.1, 0.1, 0.1, 0.01])
    present = np.asarray(HOME)
    target = safe_target(present + 0.05, present, limits)
    assert target - present == pytest.approx([0.05] * 5 + [0.01])
    assert SafetyLimits.from_config(None, None).max_step is None
