"""`lerobot-meat-convert` as a user runs it: convert, then train MEAT on the result with lerobot-train."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import TINY_POLICY_FLAGS
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.datasets.convert.cli import main

BIN = Path(sys.executable).parent


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, dest):
    (tmp_path / "episode_0.hdf5").write_text("not hdf5")
    assert main([*_flags(tmp_path, dest), "--progress=false"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lerobot-meat-convert: error: ") and "not an HDF5 file" in err and "\n" not in err
    cases = [
        ([*_flags(tmp_path, dest), "--image_height=10"], "--image_height and --image_width go together"),
        ([*_flags(tmp_path, dest, "rlds")], "--format must be one of ['aloha-hdf5', "),
        ([*_flags(tmp_path, dest), "--dataset.num_episodes=0"], "--dataset.num_episodes must be >= 1, got 0"),
        (["--format=aloha-hdf5", f"--source={tmp_path}"], "--dataset.root is required"),
        (["aloha-hdf5", str(tmp_path), str(dest)], "unrecognized arguments"),  # no positionals any more
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("lerobot-meat-convert: error: ") and message in err, err
        assert err.count("\n") == 1, err
    assert not dest.exists()


def _flags(source: Path, dest: Path, source_format: str = "aloha-hdf5") -> list[str]:
    return [f"--format={source_format}", f"--source={source}", f"--dataset.root={dest}"]


def _episodes(folder: Path, aloha_episode) -> list[Path]:
    folder.mkdir(parents=True)
    for i in range(2):
        aloha_episode(folder / f"episode_{i}.hdf5", length=4, seed=i)
    return sorted(folder.iterdir())


@pytest.mark.parametrize(
    ("destination", "relation"),
    [(".", "is"), ("..", "contains"), ("out", "lies inside")],
    ids=["is-the-source", "contains-the-source", "inside-the-source"],
)
def test_a_destination_overlapping_the_source_is_refused_and_the_source_kept(
    tmp_path, aloha_episode, capsys, destination, relation
):
    source = tmp_path / "data" / "aloha"
    episodes = _episodes(source, aloha_episode)
    (tmp_path / "data" / "meta").mkdir()
    (tmp_path / "data" / "meta" / "info.json").write_text("{}")  # so only the overlap can refuse it
    dest = (source / destination).resolve()
    assert main([*_flags(source, dest), "--overwrite=true", "--progress=false"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"the destination {dest} {relation} the input {source}" in err and "\n" not in err, err
    assert sorted(source.iterdir()) == episodes and not dest.with_name(dest.name + ".partial").exists()


def test_overwrite_refuses_a_folder_that_is_not_a_dataset(tmp_path, aloha_episode, capsys):
    source = tmp_path / "aloha"
    _episodes(source, aloha_episode)
    mine = tmp_path / "mine"
    (mine / "notes").mkdir(parents=True)
    (mine / "thesis.tex").write_text("years of work")
    assert main([*_flags(source, mine), "--overwrite=true", "--progress=false"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{mine} is not a LeRobotDataset (no meta/info.json; found notes/, thesis.tex)" in err, err
    assert (mine / "thesis.tex").read_text() == "years of work"


def test_ctrl_c_exits_130_with_one_line_and_leaves_no_dataset(tmp_path, aloha_episode, monkeypatch, capsys):
    from lerobot_meat.datasets.convert import convert as convert_module

    source = tmp_path / "aloha"
    _episodes(source, aloha_episode)

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(convert_module, "_episode_frames", interrupted)
    dest = tmp_path / "out"
    assert main([*_flags(source, dest), "--progress=false"]) == 130
    expected = "interrupted; nothing was written to --dataset.root (an existing dataset there is kept)"
    assert capsys.readouterr().err == f"lerobot-meat-convert: {expected}\n"
    assert not dest.exists() and not dest.with_name("out.partial").exists()


def test_help_lists_the_formats():
    result = subprocess.run([str(BIN / "lerobot-meat-convert"), "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "aloha-hdf5" in result.stdout and "lite6-hdf5" in result.stdout


@pytest.mark.host_line
@pytest.mark.slow
def test_lerobot_train_trains_meat_on_a_converted_dataset(tmp_path, aloha_episode):
    source = tmp_path / "aloha"
    source.mkdir()
    for i in range(2):
        aloha_episode(source / f"episode_{i}.hdf5", length=15, seed=i, compress=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    convert = [str(BIN / "lerobot-meat-convert"), *_flags(source, tmp_path / "data"), "--cameras=[cam_high]",
               "--dataset.repo_id=local/aloha", "--progress=false"]  # fmt: skip
    result = subprocess.run(convert, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads(result.stdout[: result.stdout.rindex("}") + 1])["frames"] == 30
    out = tmp_path / "train"
    train = [str(BIN / "lerobot-train"), "--policy.type=meat", *TINY_POLICY_FLAGS,
             "--dataset.repo_id=local/aloha", f"--dataset.root={tmp_path / 'data'}", f"--output_dir={out}",
             "--steps=2", "--save_freq=2", "--batch_size=2", "--num_workers=0", "--policy.device=cpu",
             "--policy.push_to_hub=false", *tracking_off_flags()]  # fmt: skip
    result = subprocess.run(train, capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    config = json.loads((out / "checkpoints" / "000002" / "pretrained_model" / "config.json").read_text())
    assert {"observation.images.cam_high", "observation.state"} <= set(config["input_features"])
