"""The `xarm` backend through the follower and leader, against a stand-in for the SDK's `XArmAPI` object.

The stand-in replaces the network boundary only (the Lite 6 controller at an IP address): it records every
call with its arguments and answers with the SDK's return conventions (`code` or `(code, value)`, 7 angles
on a 6-axis arm, `error_code` / `warn_code` attributes). Everything above it is the real code.
"""

import numpy as np
import pytest
from lerobot.cameras.opencv.configuration_opencv import OpenCVCameraConfig

from lerobot_meat.robots.lite6.arm import HOME, KEYS
from lerobot_meat.robots.lite6.camera_config import Lite6SimCameraConfig
from lerobot_meat.robots.lite6.safety import UnsafeActionError
from lerobot_meat.robots.lite6.xarm import XArmError
from lerobot_meat.robots.lite6_follower import Lite6FollowerConfig
from lerobot_meat.robots.lite6_follower.lite6_follower import Lite6Follower
from lerobot_meat.teleoperators.lite6_leader import Lite6LeaderConfig
from lerobot_meat.teleoperators.lite6_leader.lite6_leader import Lite6Leader


class StandInXArmAPI:
    """Answers like `xarm.wrapper.XArmAPI(ip, is_radian=True)` on a connected Lite 6."""

    def __init__(self, ip, is_radian=False, codes=None):
        assert is_radian is True  # the backend must ask for radians
        self.ip = ip
        self.connected = True
        self.error_code = 0
        self.warn_code = 0
        self.calls: list[tuple] = []
        self.codes = codes or {}  # method name -> code it returns
        self.angles = [*HOME, 0.0]

    def _code(self, name, *args):
        self.calls.append((name, *args))
        return self.codes.get(name, 0)

    def clean_warn(self):
        return self._code("clean_warn")

    def clean_error(self):
        return self._code("clean_error")

    def motion_enable(self, enable=True):
        return self._code("motion_enable", enable)

    def set_mode(self, mode):
        return self._code("set_mode", mode)

    def set_state(self, state):
        return self._code("set_state", state)

    def get_servo_angle(self, is_radian=None):
        self.calls.append(("get_servo_angle", is_radian))
        return self.codes.get("get_servo_angle", 0), list(self.angles)

    def set_servo_angle_j(self, angles, is_radian=None):
        code = self._code("set_servo_angle_j", list(angles), is_radian)
        if code == 0:
            self.angles = [*angles, 0.0]
        return code

    def open_lite6_gripper(self):
        return self._code("open_lite6_gripper")

    def close_lite6_gripper(self):
        return self._code("close_lite6_gripper")

    def stop_lite6_gripper(self):
        return self._code("stop_lite6_gripper")

    def set_vacuum_gripper(self, on):
        return self._code("set_vacuum_gripper", on)

    def disconnect(self):
        self.connected = False
        self.calls.append(("disconnect",))


def names(api) -> list[str]:
    return [call[0] for call in api.calls]


@pytest.fixture
def arms():
    made = []

    def factory(ip, is_radian=False, codes=None):
        made.append(StandInXArmAPI(ip, is_radian, codes))
        return made[-1]

    return made, factory


def follower(factory, **overrides) -> Lite6Follower:
    config = Lite6FollowerConfig(backend="xarm", ip="192.168.1.10", calibration_dir=None, **overrides)
    return Lite6Follower(config, api_factory=factory)


def action(joints, gripper=0.0) -> dict[str, float]:
    return dict(zip(KEYS, [*joints, gripper], strict=True))


def test_the_follower_enters_servo_mode_streams_radians_and_leaves_position_mode(arms):
    made, factory = arms
    robot = follower(factory)
    robot.connect()
    api = made[0]
    assert api.ip == "192.168.1.10"
    assert names(api)[:5] == ["clean_warn", "clean_error", "motion_enable", "set_mode", "set_state"]
    assert api.calls[3] == ("set_mode", 1) and api.calls[4] == ("set_state", 0)
    observation = robot.get_observation()
    assert list(observation) == list(KEYS)  # no cameras configured
    assert observation["joint3.pos"] == pytest.approx(1.57)
    target = np.asarray(HOME) + 0.05
    sent = robot.send_action(action(target, gripper=1.0))
    servo = [call for call in api.calls if call[0] == "set_servo_angle_j"]
    assert servo == [("set_servo_angle_j", pytest.approx(target.tolist()), True)]
    assert names(api).count("close_lite6_gripper") == 1 and sent["gripper.pos"] == 1.0
    robot.send_action(action(target, gripper=1.0))
    assert names(api).count("close_lite6_gripper") == 1  # the gripper is commanded on change only
    robot.disconnect()
    assert names(api)[-4:] == ["set_mode", "set_state", "stop_lite6_gripper", "disconnect"]
    assert api.calls[-4] == ("set_mode", 0)


def test_the_vacuum_end_effector_uses_the_vacuum_call(arms):
    made, factory = arms
    robot = follower(factory, end_effector="vacuum")
    robot.connect()
    robot.send_action(action(HOME, gripper=1.0))
    robot.send_action(action(HOME, gripper=0.0))
    assert [c for c in made[0].calls if c[0] == "set_vacuum_gripper"] == [
        ("set_vacuum_gripper", True),
        ("set_vacuum_gripper", False),
    ]
    robot.disconnect()


def test_targets_are_clipped_per_step_and_into_the_workspace_limits(arms):
    made, factory = arms
    limits = [[-1.0, 1.0], [-1.0, 1.0], [0.0, 3.0], [-1.0, 1.0], [0.0, 2.0], [-0.1, 0.1]]
    robot = follower(factory, max_relative_target=0.05, joint_limits=limits)
    robot.connect()
    far = np.asarray(HOME) + np.array([0.5, -0.5, 0.02, 0.0, 0.0, 3.0])
    sent = robot.send_action(action(far))
    expected = np.asarray(HOME) + np.array([0.05, -0.05, 0.02, 0.0, 0.0, 0.05])
    assert [sent[key] for key in KEYS[:6]] == pytest.approx(expected.tolist())
    assert made[0].calls[-2][1] == pytest.approx(expected.tolist())  # what reached the SDK
    robot.disconnect()


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"joint2.pos": float("nan")}, "not finite"),
        ({"joint5.pos": 2.5}, "outside the Lite 6's limits"),
        ({"gripper.pos": 3.0}, r"must be within \[-0.5, 1.5\]"),
        ({"joint7.pos": 0.0}, r"\['joint7.pos'\] that are not the Lite 6 follower's action features"),
        ({"joint2.pos": "0.5"}, r"`joint2.pos` must be a number, got str '0.5'"),
    ],
)
def test_nan_and_out_of_range_actions_are_refused_before_the_arm_moves(arms, bad, message):
    made, factory = arms
    robot = follower(factory)
    robot.connect()
    with pytest.raises(UnsafeActionError, match=message):
        robot.send_action({**action(HOME), **bad})
    with pytest.raises(UnsafeActionError, match="lacks"):
        robot.send_action({"joint1.pos": 0.0})
    assert "set_servo_angle_j" not in names(made[0])
    robot.disconnect()


def test_a_non_zero_return_code_is_an_error_naming_the_call_and_the_code(arms):
    made, factory = arms
    robot = follower(lambda ip, is_radian: factory(ip, is_radian, codes={"set_mode": -2}))
    with pytest.raises(XArmError, match=r"set_mode\(1\) returned code -2"):
        robot.connect()
    robot = follower(lambda ip, is_radian: factory(ip, is_radian, codes={"set_servo_angle_j": 1}))
    robot.connect()
    with pytest.raises(XArmError, match=r"set_servo_angle_j\(\.\.\., is_radian=True\) returned code 1"):
        robot.send_action(action(HOME))


def test_a_controller_warning_stops_the_follower(arms):
    made, factory = arms
    robot = follower(factory)
    robot.connect()
    made[0].warn_code = 24
    with pytest.raises(XArmError, match="warning 24"):
        robot.get_observation()
    assert made[0].calls[-1] == ("set_state", 4)  # stopped before the error was raised
    with pytest.raises(XArmError, match="warning 24"):
        robot.send_action(action(HOME))
    assert "set_servo_angle_j" not in names(made[0])


def test_the_leader_is_read_in_teach_mode_and_left_in_position_mode(arms, monkeypatch):
    made, factory = arms
    monkeypatch.setattr(
        "lerobot_meat.teleoperators.lite6_leader.keyboard.EndEffectorKeys.start_listener", lambda self: None
    )  # the keyboard listener needs a display; its keys are pressed below
    leader = Lite6Leader(Lite6LeaderConfig(backend="xarm", ip="192.168.1.11"), api_factory=factory)
    leader.connect()
    api = made[0]
    assert ("set_mode", 2) in api.calls and "set_servo_angle_j" not in names(api)
    api.angles = [0.1, 0.2, 1.3, 0.4, 1.5, 0.6, 0.0]  # moved by hand
    leader.keys.press("0")
    assert leader.get_action() == action([0.1, 0.2, 1.3, 0.4, 1.5, 0.6], gripper=1.0)
    leader.keys.press("1")
    assert leader.get_action()["gripper.pos"] == 0.0
    leader.disconnect()
    assert names(api)[-3:] == ["set_mode", "set_state", "disconnect"] and api.calls[-3] == ("set_mode", 0)


def test_configs_refuse_bad_values_naming_the_field():
    with pytest.raises(ValueError, match="robot.ip"):
        Lite6FollowerConfig(backend="xarm")
    with pytest.raises(ValueError, match="robot.backend"):
        Lite6FollowerConfig(backend="gazebo", ip="1.2.3.4")
    with pytest.raises(ValueError, match="max_relative_target"):
        Lite6FollowerConfig(ip="1.2.3.4", max_relative_target=-0.1)
    with pytest.raises(ValueError, match="joint_limits"):
        Lite6FollowerConfig(ip="1.2.3.4", joint_limits=[[-7.0, 7.0]] * 6)
    opencv = OpenCVCameraConfig(index_or_path=0, width=64, height=48, fps=20)
    with pytest.raises(ValueError, match=r"must be `type: lite6_sim`; \['side'\]"):
        Lite6FollowerConfig(backend="mujoco", cameras={"side": opencv})
    with pytest.raises(ValueError, match="need `robot.backend=mujoco`"):
        Lite6FollowerConfig(ip="1.2.3.4", cameras={"side": Lite6SimCameraConfig()})
    with pytest.raises(ValueError, match="gripper only"):
        Lite6FollowerConfig(backend="mujoco", end_effector="vacuum")
    with pytest.raises(ValueError, match="teleop.ip"):
        Lite6LeaderConfig(backend="xarm")
    with pytest.raises(ValueError, match="open_key"):
        Lite6LeaderConfig(ip="1.2.3.4", open_key="0")
