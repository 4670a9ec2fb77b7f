"""The paper's Lite 6 HDF5 format: action, qpos, qangl and one dataset per camera, at 20 Hz."""

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat.datasets.convert import get_source_format
from lerobot_meat.datasets.convert.convert import convert


def test_lite6_episodes_convert_with_qpos_as_state_and_qangl_kept(tmp_path, lite6_episode):
    source = tmp_path / "chopsticks"
    source.mkdir()
    # Natural order: episode_2 comes before episode_10.
    second = lite6_episode(source / "episode_10.hdf5", length=6, seed=10)
    first = lite6_episode(source / "episode_2.hdf5", length=5, seed=2)
    summary = convert(get_source_format("lite6-hdf5"), source, tmp_path / "out", progress=False)
    assert (summary.frames, summary.fps, summary.cameras) == (11, 20, ["top", "wrist"])
    dataset = LeRobotDataset("local/out", root=tmp_path / "out")
    frames = dataset.hf_dataset.with_format("numpy")
    assert dataset.fps == 20 and dataset.meta.robot_type == "lite6"
    assert dataset.features["observation.state"]["shape"] == (7,)
    np.testing.assert_array_equal(
        np.stack(frames["observation.state"]), np.concatenate([first[1], second[1]]).astype(np.float32)
    )
    np.testing.assert_array_equal(
        np.stack(frames["qangl"]), np.concatenate([first[2], second[2]]).astype(np.float32)
    )
    np.testing.assert_array_equal(
        np.stack(frames["action"]), np.concatenate([first[0], second[0]]).astype(np.float32)
    )
    np.testing.assert_array_equal(np.asarray(frames["episode_index"]).ravel(), [0] * 5 + [1] * 6)
