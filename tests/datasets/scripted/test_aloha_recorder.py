"""`lerobot_meat.datasets.scripted.aloha_recorder`: recorded datasets load with phase labels and cameras at a
chosen size, an existing root is refused unless overwritten (by `RecordingConfig` and so by the CLI), and an
interrupted recording leaves no dataset."""

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import lerobot_meat.datasets.scripted.aloha_recorder as recorder
from lerobot_meat.command_line import CommandError
from lerobot_meat.datasets.scripted import cli
from lerobot_meat.datasets.scripted.aloha import TransferCubeScript
from lerobot_meat.datasets.scripted.aloha_recorder import RecordingConfig, record_scripted_dataset
from lerobot_meat.observation import ObservationSpec
from lerobot_meat.tasks import TASKS


def test_recorded_state_only_dataset_loads_with_phase_labels(tmp_path):
    root = tmp_path / "tc"
    summary = record_scripted_dataset(
        RecordingConfig(
            "transfer_cube", root, num_episodes=2, observation=ObservationSpec([], environment_state=True)
        )
    )
    assert (summary["n_episodes"], summary["n_success"], summary["n_saved"]) == (2, 2, 2)
    assert json.loads((root / "scripted_summary.json").read_text())["n_success"] == 2
    dataset = LeRobotDataset("local/tc", root=root)
    assert dataset.num_episodes == 2 and dataset.num_frames == 800 and dataset.fps == 50
    assert set(dataset.features) >= {"observation.state", "action", "observation.environment_state",
                                     "reward_stage", "phase_index"}  # fmt: skip
    assert not any(key.startswith("observation.images") for key in dataset.features)
    assert dataset.features["phase_index"]["names"] == TransferCubeScript().phase_names
    frames = dataset.hf_dataset.with_format("numpy")
    phase = np.asarray(frames["phase_index"]).ravel()[:400]
    stage = np.asarray(frames["reward_stage"]).ravel()[:400]
    assert np.all(np.diff(phase) >= 0) and set(phase) == set(range(5))
    assert np.all(np.diff(stage) >= 0) and stage[-1] == 4
    assert dataset[0]["task"] == TASKS["transfer_cube"].instruction


def test_recording_cameras_at_a_chosen_size(tmp_path):
    root = tmp_path / "cams"
    observation = ObservationSpec(["top", "angle"], image_height=24, image_width=32, shadows=False)
    cfg = RecordingConfig("transfer_cube", root, num_episodes=1, observation=observation, episode_length=40)
    record_scripted_dataset(cfg)
    item = LeRobotDataset("local/cams", root=root)[10]
    assert item["observation.images.top"].shape == (3, 24, 32)
    assert item["observation.images.angle"].shape == (3, 24, 32)
    assert item["observation.state"].shape == (14,) and item["action"].shape == (14,)


def test_existing_root_is_refused_unless_overwrite(tmp_path):
    root = tmp_path / "tc"
    root.mkdir()
    with pytest.raises(FileExistsError, match="--overwrite"):
        RecordingConfig("transfer_cube", root)
    with pytest.raises(CommandError, match="pass --overwrite=true"):
        cli.recording_config(cli.COMMAND.parse(["--task=transfer_cube", f"--dataset.root={root}"]))
    RecordingConfig("transfer_cube", root, overwrite=True)  # allowed: an empty folder holds nothing to lose


def test_overwrite_refuses_a_root_that_is_not_a_dataset(tmp_path, capsys):
    root = tmp_path / "home"
    root.mkdir()
    (root / "photos").mkdir()
    refused = r"home is not a LeRobotDataset \(no meta/info.json; found photos/\)"
    with pytest.raises(FileExistsError, match=refused):
        RecordingConfig("transfer_cube", root, overwrite=True)
    assert cli.main(["--task=transfer_cube", f"--dataset.root={root}", "--overwrite=true"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lerobot-meat-scripted: error: ") and "is not a LeRobotDataset" in err
    assert (root / "photos").is_dir()


def test_an_interrupted_recording_leaves_no_dataset(tmp_path, monkeypatch):
    root = tmp_path / "tc"
    real = recorder.run_scripted_episode
    calls = {"n": 0}

    def crash_on_second(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("simulated Ctrl-C")
        return real(*args, **kwargs)

    monkeypatch.setattr(recorder, "run_scripted_episode", crash_on_second)
    state_only = ObservationSpec([], environment_state=True)
    with pytest.raises(KeyboardInterrupt):
        record_scripted_dataset(
            RecordingConfig("transfer_cube", root, num_episodes=3, observation=state_only)
        )
    assert not root.exists() and not root.with_name("tc.partial").exists()
    with pytest.raises(Exception):  # noqa: B017 - nothing there to load
        LeRobotDataset("local/tc", root=root)


def test_ctrl_c_on_the_command_exits_130_with_one_line_after_cleanup(tmp_path, monkeypatch, capsys):
    root = tmp_path / "tc"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(recorder, "run_scripted_episode", interrupted)
    argv = ["--task=transfer_cube", f"--dataset.root={root}", "--cameras=[]", "--environment_state=true"]
    assert cli.main(argv) == 130
    expected = (
        "lerobot-meat-scripted: interrupted; nothing was written to --dataset.root (an existing dataset "
        "there is kept)"
    )
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == expected and "Traceback" not in err  # after the progress bar
    assert not root.exists() and not root.with_name("tc.partial").exists()
