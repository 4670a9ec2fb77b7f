"""The simulated Lite 6 through LeRobot's own commands, as subprocesses: `lerobot-teleoperate`,
`lerobot-record` with the leader, `lerobot-train --policy.type=meat` on it, and the checkpoint deployed with
`lerobot-record --policy.path` (LeRobot 0.4) or `lerobot-rollout --strategy.type=episodic` (0.7: with
`--inference.type=sync`, with chunk inference in a background thread, and with chunks served by
`lerobot-policy-server` from another process over Zenoh on loopback), and on 0.4 chunks from
`lerobot-meat-policy-server` to LeRobot 0.4's robot client over gRPC on loopback."""

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from helpers import DEPLOYMENT_INFERENCE, DEPLOYMENT_PREFIX, deploy_command, train_command
from lerobot_meat.serving.policy_server import LEROBOT_0_7_WAY

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
CAMERAS = (
    "{side: {type: lite6_sim, width: 64, height: 48, fps: 20}, "
    "front: {type: lite6_sim, width: 64, height: 48, fps: 20}}"
)
ROBOT = ["--robot.type=lite6_follower", "--robot.backend=mujoco", f"--robot.cameras={CAMERAS}"]
LEADER = ["--teleop.type=lite6_leader", "--teleop.backend=mujoco", "--teleop.end_effector_input=trajectory"]
KEYS = [f"joint{i}.pos" for i in range(1, 7)] + ["gripper.pos"]
# The follower's largest gap between a target and the joints read one tick later (scripted leader motion).
TRACKING_TOLERANCE_RAD = 0.1


def run(cmd: list[str], cwd: Path, timeout: int = 300) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["HF_HOME"] = str(cwd / "hf_home")  # LeRobot creates calibration folders under it
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{output[-4000:]}"
    return output


def tracking_error(output: str) -> tuple[float, int]:
    match = re.search(r"largest tracking error ([0-9.]+) rad over (\d+) steps", output)
    assert match, f"the follower logged no tracking error:\n{output[-2000:]}"
    return float(match.group(1)), int(match.group(2))


def record_flags(root: Path, repo_id: str, episodes: int, seconds: float) -> list[str]:
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        "--dataset.fps=20",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={seconds}",
        "--dataset.reset_time_s=0.5",
        "--dataset.single_task=move the arm",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
    ]  # images are stored as video: LeRobot 0.4.4's lerobot-record drops cameras with --dataset.video=false


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    cwd = tmp_path_factory.mktemp("record")
    run(
        [str(BIN / "lerobot-record"), *ROBOT, *LEADER, *record_flags(cwd / "lite6", "local/lite6", 2, 2)], cwd
    )
    return cwd / "lite6"


DEPLOYMENT, SEMANTICS = "meat_lite6", "lite6_follower_joint_positions"


def free_loopback_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for(text: str, log: Path, process: subprocess.Popen, seconds: float = 120) -> None:
    deadline = time.monotonic() + seconds
    while text not in log.read_text():
        assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
        time.sleep(0.5)


@contextmanager
def policy_server(checkpoint: Path, cwd: Path) -> Iterator[tuple[str, Path]]:
    """`lerobot-policy-server` serving the checkpoint on a free loopback port until the block ends; yields
    its Zenoh endpoint and its log (DEBUG: the advertised contract is in it)."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    image = "shape: [48, 64, 3], dtype: uint8, kind: rgb, semantics: camera_hwc"
    names = f"[{', '.join(KEYS)}]"
    state = f"name: observation.state, shape: [7], dtype: float32, names: {names}, semantics: {SEMANTICS}"
    cameras = [f"{{name: observation.images.{camera}, {image}}}" for camera in ("side", "front")]
    features = f"[{{{state}}}, {', '.join(cameras)}]"
    log = cwd / "policy_server.log"
    command = [str(BIN / "lerobot-policy-server"), f"--deployment={DEPLOYMENT}", f"--semantics={SEMANTICS}",
               f"--model.repo_or_path={checkpoint}", "--model.device=cpu", "--robot_type=lite6_follower",
               f"--features={features}", "--action_feature.name=action", "--action_feature.shape=[7]",
               "--action_feature.dtype=float32", f"--action_feature.names={names}",
               f"--action_feature.semantics={SEMANTICS}", "--execution.action_fps=20", "--log_level=DEBUG",
               f"--zenoh.listen_endpoints=[{endpoint}]"]  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(cwd / "hf_home")}
    with log.open("w") as out:
        server = subprocess.Popen(command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for("Policy server ready", log, server)
        yield endpoint, log
    finally:
        server.terminate()
        assert server.wait(timeout=60) == 0, log.read_text()[-3000:]


def test_teleoperate_the_simulated_follower_tracks_the_simulated_leader(tmp_path):
    cmd = [str(BIN / "lerobot-teleoperate"), *ROBOT, *LEADER, "--fps=50", "--teleop_time_s=3"]
    error, steps = tracking_error(run(cmd, tmp_path))
    assert steps > 50  # about 150 ticks at 50 Hz over 3 s, fewer on a loaded machine
    assert error < TRACKING_TOLERANCE_RAD


def test_record_with_the_leader_writes_7d_action_and_state_and_both_cameras(recorded):
    dataset = LeRobotDataset("local/lite6", root=recorded, video_backend="pyav")
    assert dataset.meta.robot_type == "lite6_follower"
    assert dataset.num_episodes == 2 and dataset.fps == 20
    features = dataset.meta.features
    assert features["action"]["names"] == KEYS and features["observation.state"]["names"] == KEYS
    assert features["observation.images.side"]["shape"] == (48, 64, 3)  # the size asked
    assert features["observation.images.front"]["shape"] == (48, 64, 3)
    frames = dataset.hf_dataset.with_format("numpy")
    action, state = np.stack(frames["action"]), np.stack(frames["observation.state"])
    assert 20 <= len(action) <= 2 * 2 * 20  # two 2 s episodes at 20 Hz (fewer frames if ticks overran)
    assert np.ptp(action[:, :6], axis=0).max() > 0.01  # the leader moved
    # The scripted leader closes the gripper for the second half of every 4 s: open in the first episode,
    # closed for most of the second; the follower's end-effector state is the command it sent.
    assert set(action[:, 6].tolist()) == {0.0, 1.0} and set(state[:, 6].tolist()) == {0.0, 1.0}
    # Within an episode, the follower's state follows the leader's action one tick later.
    same_episode = np.diff(np.asarray(frames["episode_index"])) == 0
    gap = np.abs(state[1:, :6] - action[:-1, :6])[same_episode]
    assert gap.max() < TRACKING_TOLERANCE_RAD
    image = dataset[0]["observation.images.side"]
    assert tuple(image.shape) == (3, 48, 64) and float(image.std()) > 0.01  # a rendered scene, not blank


@pytest.fixture(scope="module")
def trained_on_recording(recorded, tmp_path_factory) -> Path:
    cwd = tmp_path_factory.mktemp("train")
    run(train_command(recorded, "local/lite6", cwd / "train"), cwd)
    return cwd / "train" / "checkpoints" / "last" / "pretrained_model"


@pytest.mark.parametrize("inference", DEPLOYMENT_INFERENCE)
def test_meat_trains_on_the_recording_and_drives_the_simulated_arm(trained_on_recording, inference, tmp_path):
    checkpoint = trained_on_recording
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["type"] == "meat"
    assert config["input_features"]["observation.state"]["shape"] == [7]
    assert set(config["input_features"]) >= {"observation.images.side", "observation.images.front"}

    repo_id = f"local/{DEPLOYMENT_PREFIX}lite6"
    # Sync inference runs the policy inside the tick: its first call (graph capture when compiled, about 6 s
    # on a fast 2-core machine, over 9 s on a slow one with the other test worker busy) holds the loop, so
    # those episodes get the time to show ticks after it.
    seconds = {"sync": 3, "sync_compiled": 30}.get(inference, 1.5)
    flags = record_flags(tmp_path / "eval", repo_id, 1, seconds)
    if inference == "remote":
        with policy_server(checkpoint, tmp_path) as (endpoint, server_log):
            served_by = {"deployment": DEPLOYMENT, "semantics": SEMANTICS, "endpoint": endpoint}
            remote = [f"--inference.{key}={value}" for key, value in served_by.items()]
            output = run(deploy_command(ROBOT, None, flags, 20, inference, remote), tmp_path)
        served = server_log.read_text()
        # The contract it advertised describes the checkpoint: 10-step chunks, all played, its features.
        contract = re.search(r"capabilities=PolicyCapabilities\((.*)", served)
        assert contract, served[-3000:]
        for text in ("prediction_steps=10", "execution_steps=10", "'observation.state'",
                     "'observation.images.side'", "'observation.images.front'", "name='action'"):  # fmt: skip
            assert text in contract.group(1), (text, contract.group(1)[:2000])
        assert "reason=client_close" in served, served[-3000:]  # the rollout let go of the deployment itself
    else:
        output = run(deploy_command(ROBOT, checkpoint, flags, fps=20, inference=inference), tmp_path)
    _, steps = tracking_error(output)
    assert steps >= 5, output[-3000:]  # the policy's actions reached the arm
    run_data = LeRobotDataset(repo_id, root=tmp_path / "eval", video_backend="pyav")
    frames = run_data.hf_dataset.with_format("numpy")
    action = np.stack(frames["action"])
    assert action.shape[1] == 7 and np.isfinite(action).all()


def test_lerobot_0_4s_async_robot_client_drives_the_simulated_arm_from_a_meat_policy_server(
    trained_on_recording, tmp_path, monkeypatch
):
    """LeRobot 0.4: `lerobot-meat-policy-server` (LeRobot's own server, MEAT admitted, in a process of its
    own) serves chunks over gRPC on loopback to LeRobot's own robot client on the simulated arm. The client
    runs here as its CLI runs it (the control loop in this thread, the action receiver in another); after
    five chunks its run is ended as Ctrl-C ends it and its own `stop()` disconnects the arm. LeRobot 0.7 has
    no such server: the command says what to use instead, exit 2."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf_home")}
    server_command = [str(BIN / "lerobot-meat-policy-server")]
    if DEPLOYMENT_INFERENCE != (None,):  # LeRobot 0.7
        result = subprocess.run(server_command, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert result.returncode == 2 and LEROBOT_0_7_WAY in result.stderr, result.stderr[-2000:]
        return
    monkeypatch.chdir(tmp_path)  # LeRobot's client writes its log file under ./logs
    import draccus
    from lerobot.async_inference.configs import RobotClientConfig
    from lerobot.async_inference.robot_client import RobotClient
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # as the client's CLI does first: the lite6_follower robot type
    port = free_loopback_port()
    server_log = tmp_path / "server.log"
    with server_log.open("w") as out:
        server = subprocess.Popen([*server_command, "--host=127.0.0.1", f"--port={port}", "--fps=20"],
                                  cwd=tmp_path, env=env, stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
    try:
        wait_for("PolicyServer started", server_log, server)
        client_config = draccus.parse(RobotClientConfig, args=[
            *ROBOT, "--task=move the arm", f"--server_address=127.0.0.1:{port}", "--policy_type=meat",
            f"--pretrained_name_or_path={trained_on_recording}", "--policy_device=cpu",
            "--actions_per_chunk=10", "--chunk_size_threshold=0.5", "--fps=20"])  # fmt: skip
        client = RobotClient(client_config)
        assert client.start(), server_log.read_text()[-3000:]

        def chunks_served() -> int:
            return len(re.findall(r"Action chunk #\d+ generated", server_log.read_text()))

        def end_the_run_after_five_chunks() -> None:
            deadline = time.monotonic() + 180
            while chunks_served() < 5 and time.monotonic() < deadline:
                time.sleep(0.5)
            client.shutdown_event.set()  # what `client.running` reads: both loops return

        receiver = threading.Thread(target=client.receive_actions, daemon=True)
        watcher = threading.Thread(target=end_the_run_after_five_chunks, daemon=True)
        receiver.start()
        watcher.start()
        try:
            # In this thread, as the client's CLI runs it: the simulated cameras' EGL context is this thread's
            # (the arm connected here).
            client.control_loop(task=client_config.task)
        finally:
            client.stop()  # what the client's CLI does after its loop: the arm disconnects
            receiver.join(timeout=60)
        assert not receiver.is_alive() and chunks_served() >= 5, server_log.read_text()[-3000:]
    finally:
        server.terminate()
        server.wait(timeout=60)
    served = server_log.read_text()
    assert "Policy type: meat" in served, served[-3000:]
    # The follower's own count of the targets it tracked: the served actions reached the arm, each within the
    # per-step clip of the safety layer (a target the arm had no tick to move toward yet sits at the clip).
    tracking = client.robot.tracking
    assert tracking.samples >= 5 and tracking.max_rad <= client.robot.config.max_relative_target + 1e-6
    request_ms = [float(ms) for ms in re.findall(r"Observation \d+ \| Total time: ([0-9.]+)ms", served)]
    assert request_ms and all(ms > 0 for ms in request_ms)
