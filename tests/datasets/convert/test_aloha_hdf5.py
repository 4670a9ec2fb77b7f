"""The ACT / ALOHA HDF5 format: plain and JPEG-compressed images, values equal to the source's."""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat.datasets.convert import ConvertOptions, get_source_format
from lerobot_meat.datasets.convert.convert import convert


def frames_of(root, repo_id="local/out"):
    dataset = LeRobotDataset(repo_id, root=root)
    return dataset, dataset.hf_dataset.with_format("numpy")


@pytest.mark.parametrize("compress", [False, True])
def test_episodes_convert_with_their_values_and_images(tmp_path, aloha_episode, compress):
    source = tmp_path / "sim_transfer_cube"
    source.mkdir()
    written = [
        aloha_episode(source / f"episode_{i}.hdf5", length=8 + i, seed=i, compress=compress) for i in (0, 1)
    ]
    summary = convert(get_source_format("aloha-hdf5"), source, tmp_path / "out", progress=False)
    assert (summary.episodes, summary.frames, summary.cameras, summary.fps) == (
        2,
        17,
        ["cam_high", "cam_low"],
        50,
    )
    dataset, frames = frames_of(tmp_path / "out")
    assert dataset.num_episodes == 2 and dataset.fps == 50 and dataset.meta.robot_type == "aloha"
    assert dataset.features["observation.state"]["names"][0] == "left_waist"
    assert set(dataset.features) >= {"observation.velocity", "observation.images.cam_high", "action"}
    actions = np.concatenate([action for action, _, _ in written])
    states = np.concatenate([qpos for _, qpos, _ in written]).astype(np.float32)
    np.testing.assert_array_equal(np.stack(frames["action"]), actions)
    np.testing.assert_array_equal(np.stack(frames["observation.state"]), states)
    np.testing.assert_array_equal(np.stack(frames["observation.velocity"]), states * 2)
    assert dataset[0]["task"] == "sim_transfer_cube"  # the source folder's name by default
    # Images are stored losslessly (PNG): frame 3 of episode 1 is the source's, decoded.
    item = dataset[8 + 3]
    image = (item["observation.images.cam_low"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    np.testing.assert_array_equal(image, written[1][2]["cam_low"][3])


def test_compressed_frames_decode_whatever_the_order_of_compress_len(tmp_path, aloha_episode, dest):
    """ALOHA's recorder writes /compress_len rows in its camera list's order, not the group's."""
    cameras = ("cam_low", "cam_high", "cam_left_wrist")
    _, _, decoded = aloha_episode(tmp_path / "episode_0.hdf5", length=4, compress=True, cameras=cameras)
    convert(get_source_format("aloha-hdf5"), tmp_path, dest, progress=False)
    dataset, _ = frames_of(dest)
    for camera in cameras:
        image = dataset[2][f"observation.images.{camera}"].permute(1, 2, 0).numpy() * 255
        np.testing.assert_array_equal(image.round().astype(np.uint8), decoded[camera][2])


def test_cameras_are_chosen_and_resized(tmp_path, aloha_episode):
    aloha_episode(tmp_path / "episode_0.hdf5", qvel=False)
    options = ConvertOptions(cameras=("cam_low",), image_size=(12, 16), task="hand the cube over")
    convert(
        get_source_format("aloha-hdf5"),
        tmp_path / "episode_0.hdf5",
        tmp_path / "out",
        options,
        progress=False,
    )
    dataset, _ = frames_of(tmp_path / "out")
    assert [key for key in dataset.features if key.startswith("observation.images")] == [
        "observation.images.cam_low"
    ]
    assert dataset[0]["observation.images.cam_low"].shape == (3, 12, 16)
    assert "observation.velocity" not in dataset.features and dataset[0]["task"] == "hand the cube over"


def test_cameras_can_be_stored_as_videos(tmp_path, aloha_episode, dest):
    aloha_episode(tmp_path / "episode_0.hdf5", length=10, cameras=("cam_high",))
    summary = convert(get_source_format("aloha-hdf5"), tmp_path, dest, video=True, progress=False)
    dataset = LeRobotDataset("local/out", root=dest, video_backend="pyav")
    assert summary.video and dataset.meta.video_keys == ["observation.images.cam_high"]
    assert dataset[9]["observation.images.cam_high"].shape == (3, 24, 32)
