"""Bad input is refused before anything is written, naming the file, the dataset and what was expected; an
interrupted conversion leaves no dataset."""

import h5py
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat.datasets.convert import ConversionError, ConvertOptions, get_source_format
from lerobot_meat.datasets.convert import convert as convert_module
from lerobot_meat.datasets.convert.convert import convert

ALOHA = get_source_format("aloha-hdf5")


def break_file(path, edit):
    with h5py.File(path, "a") as file:
        edit(file)


def replace(name, data):
    def edit(file):
        del file[name]
        file.create_dataset(name, data=data)

    return edit


LENGTHS = r"'(action|observations/qpos)' has (5|12) frames but '(observations/qpos|action)' has (12|5)"
BROKEN = [
    (lambda f: f.__delitem__("observations/qpos"), r"'observations/qpos' is missing"),
    (replace("action", np.zeros((5, 14))), LENGTHS),
    (
        replace("action", np.full((12, 14), np.nan)),
        r"'action' has NaN or infinite values \(first at frame 0\)",
    ),
    (
        replace("observations/images/cam_high", np.zeros((12, 24, 32), np.uint8)),
        r"'observations/images/cam_high' has shape \(12, 24, 32\); expected 4",
    ),
    (replace("observations/qpos", np.zeros(12)), r"'observations/qpos' has shape \(12,\); expected 2"),
]


@pytest.mark.parametrize("edit, message", BROKEN)
def test_a_broken_episode_is_refused_naming_its_file_and_dataset(
    tmp_path, aloha_episode, edit, message, dest
):
    aloha_episode(tmp_path / "episode_0.hdf5")
    aloha_episode(tmp_path / "episode_1.hdf5")
    break_file(tmp_path / "episode_1.hdf5", edit)
    with pytest.raises(ConversionError, match=message) as error:
        convert(ALOHA, tmp_path, dest, progress=False)
    assert "episode_1.hdf5" in str(error.value)
    assert not dest.exists() and not dest.with_name("out.partial").exists()


def test_files_that_are_not_hdf5_and_empty_folders_are_refused(tmp_path, dest):
    (tmp_path / "episode_0.hdf5").write_text("not hdf5")
    with pytest.raises(ConversionError, match=r"episode_0.hdf5: not an HDF5 file"):
        convert(ALOHA, tmp_path, dest, progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConversionError, match="no .hdf5/.h5 episode files"):
        convert(ALOHA, tmp_path / "empty", tmp_path / "out", progress=False)
    with pytest.raises(ConversionError, match="no such file or directory"):
        convert(ALOHA, tmp_path / "missing", tmp_path / "out", progress=False)


def test_episodes_must_agree_on_cameras_and_sizes(tmp_path, aloha_episode, dest):
    aloha_episode(tmp_path / "episode_0.hdf5")
    aloha_episode(tmp_path / "episode_1.hdf5", image_shape=(20, 32, 3))
    with pytest.raises(ConversionError, match=r"episode_1.hdf5: camera 'cam_high' frames are \(20, 32, 3\)"):
        convert(ALOHA, tmp_path, dest, progress=False)
    with pytest.raises(
        ConversionError, match=r"no camera \['wrist'\]; its cameras are \['cam_high', 'cam_low'\]"
    ):
        convert(ALOHA, tmp_path, dest, ConvertOptions(cameras=("wrist",)), progress=False)
    # Resizing every camera to one size makes different stored sizes fine.
    convert(ALOHA, tmp_path, dest, ConvertOptions(image_size=(10, 16)), progress=False)
    assert LeRobotDataset("local/out", root=dest)[0]["observation.images.cam_high"].shape == (
        3,
        10,
        16,
    )
    aloha_episode(tmp_path / "episode_1.hdf5", cameras=("cam_high",))
    with pytest.raises(ConversionError, match=r"episode_1.hdf5: no camera 'cam_low'"):
        convert(ALOHA, tmp_path, dest.with_name("out2"), progress=False)


def test_a_truncated_file_is_refused_naming_it(tmp_path, aloha_episode, dest):
    path = tmp_path / "episode_0.hdf5"
    aloha_episode(path)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ConversionError, match=r"episode_0.hdf5: (cannot be read as HDF5|not an HDF5 file)"):
        convert(ALOHA, tmp_path, dest, progress=False)


def test_lite6_vectors_must_be_7d_and_other_datasets_cameras(tmp_path, lite6_episode, dest):
    lite6 = get_source_format("lite6-hdf5")
    for edit, message in [
        (replace("qpos", np.zeros((10, 6))), r"'qpos' has shape \(10, 6\); expected \(T, 7\)"),
        (
            lambda f: f.create_dataset("notes", data=np.zeros(10)),
            r"'notes' is \(10,\) float64; every dataset",
        ),
    ]:
        lite6_episode(tmp_path / "episode_0.hdf5")
        break_file(tmp_path / "episode_0.hdf5", edit)
        with pytest.raises(ConversionError, match=message):
            convert(lite6, tmp_path, dest, progress=False)


def test_formats_are_found_by_module():
    from lerobot_meat.datasets.convert import source_formats

    assert {"aloha-hdf5", "lite6-hdf5", "minari", "robomimic"} <= set(source_formats())
    assert list(source_formats()) == sorted(source_formats())
    with pytest.raises(ValueError, match=r"format must be one of \['aloha-hdf5', 'lite6-hdf5'"):
        get_source_format("rlds")


def test_an_existing_destination_is_kept_unless_overwrite(tmp_path, aloha_episode):
    aloha_episode(tmp_path / "episode_0.hdf5", length=4)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="--overwrite"):
        convert(ALOHA, tmp_path / "episode_0.hdf5", tmp_path / "out", progress=False)
    assert (tmp_path / "out" / "keep.txt").read_text() == "mine"
    # --overwrite replaces a dataset, never a folder of someone's files
    refused = r"out is not a LeRobotDataset \(no meta/info.json; found keep.txt\)"
    with pytest.raises(FileExistsError, match=refused):
        convert(ALOHA, tmp_path / "episode_0.hdf5", tmp_path / "out", overwrite=True, progress=False)
    assert (tmp_path / "out" / "keep.txt").read_text() == "mine"
    (tmp_path / "out" / "keep.txt").unlink()
    convert(ALOHA, tmp_path / "episode_0.hdf5", tmp_path / "out", overwrite=True, progress=False)
    convert(ALOHA, tmp_path / "episode_0.hdf5", tmp_path / "out", overwrite=True, progress=False)
    assert (tmp_path / "out" / "meta" / "info.json").is_file()


def test_an_interrupted_conversion_leaves_no_dataset(tmp_path, aloha_episode, monkeypatch, dest):
    for i in range(3):
        aloha_episode(tmp_path / f"episode_{i}.hdf5", length=4, seed=i)
    real = convert_module._episode_frames
    calls = {"n": 0}

    def interrupt_on_third(*args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("simulated Ctrl-C")
        return real(*args)

    monkeypatch.setattr(convert_module, "_episode_frames", interrupt_on_third)
    with pytest.raises(KeyboardInterrupt):
        convert(ALOHA, tmp_path, dest, progress=False)
    assert not dest.exists() and not dest.with_name("out.partial").exists()


def test_read_ahead_workers_give_the_same_dataset(tmp_path, aloha_episode):
    (tmp_path / "src").mkdir()
    for i in range(4):
        aloha_episode(tmp_path / "src" / f"episode_{i}.hdf5", length=5 + i, seed=i)
    convert(ALOHA, tmp_path / "src", tmp_path / "serial", progress=False)
    convert(ALOHA, tmp_path / "src", tmp_path / "parallel", num_workers=2, progress=False)
    serial = LeRobotDataset("local/serial", root=tmp_path / "serial")
    parallel = LeRobotDataset("local/parallel", root=tmp_path / "parallel")
    assert serial.num_frames == parallel.num_frames == 26
    for index in (0, 7, 25):
        for key in ("action", "observation.state", "observation.images.cam_high"):
            np.testing.assert_array_equal(serial[index][key].numpy(), parallel[index][key].numpy())
