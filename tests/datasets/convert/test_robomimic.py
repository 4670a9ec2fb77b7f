"""The robomimic format: files written here from short robosuite rollouts (states, actions, observations,
attributes, masks) convert with stored observations and with images re-rendered from the states; broken
files are refused naming the file and the key; an interrupted conversion leaves nothing that loads."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from helpers import TINY_POLICY_FLAGS
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.datasets.convert import ConversionError, ConvertOptions, aloha_hdf5
from lerobot_meat.datasets.convert import convert as convert_module
from lerobot_meat.datasets.convert.convert import convert
from lerobot_meat.datasets.convert.robomimic import (
    Demo,
    RobomimicHdf5,
    RobosuiteVersionWarning,
    rollout_demo,
    write_file,
)
from lerobot_meat.tasks import get_task

SIZE = (32, 32)  # small frames keep re-rendering cheap
CAMERA = "agentview"
# Re-rendering a state gives the frame the rollout rendered at that state; a few pixels may differ by a level.
IMAGE_TOLERANCE = 1.0  # mean absolute difference, in gray levels


def record(task_name: str, length: int, seed: int, images: bool = True) -> tuple[Demo, dict[str, np.ndarray]]:
    """A short random rollout as robomimic records a demo (observations stored, or only the states)."""
    cameras = (CAMERA,) if images else ()
    demo, agent_pos, objects, frames = rollout_demo(get_task(task_name), length, seed, cameras, SIZE)
    if not images:
        return states_only(demo), {"agent_pos": agent_pos, "object": objects}
    return demo, {"agent_pos": agent_pos, "object": objects, "image": frames[CAMERA]}


@pytest.fixture(scope="module", params=["tool_hang", "transport"])
def rollouts(request):
    """Two demos of the task: (task name, [(demo, low-dim observations)])."""
    return request.param, [record(request.param, length=4 + i, seed=i) for i in range(2)]


def write(path: Path, task_name: str, demos: list[Demo], masks=None, **kwargs) -> Path:
    names = {f"demo_{i}": demo for i, demo in enumerate(demos)}
    write_file(path, get_task(task_name).gym_id, names, masks or {"train": list(names)}, **kwargs)
    return path


def states_only(demo: Demo) -> Demo:
    return Demo(demo.actions, demo.states, demo.model_file, {})


def load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root)


def column(dataset: LeRobotDataset, key: str) -> np.ndarray:
    return np.stack([dataset[i][key].numpy() for i in range(dataset.num_frames)])


def test_stored_observations_convert_as_stored(tmp_path, rollouts):
    task_name, recorded = rollouts
    source = write(tmp_path / "ph.hdf5", task_name, [demo for demo, _ in recorded])
    summary = convert(RobomimicHdf5(), source, tmp_path / "out", progress=False)
    dataset = load(tmp_path / "out")
    task = get_task(task_name)
    assert (summary.episodes, summary.frames, summary.cameras, summary.fps) == (2, 9, [CAMERA], 20)
    assert dataset.meta.features["observation.state"]["names"] == list(task.state_names)
    assert dataset.meta.features["observation.environment_state"]["shape"] == (task.env_state_size,)
    assert dataset[0]["task"] == task.instruction
    actions = np.concatenate([demo.actions for demo, _ in recorded]).astype(np.float32)
    np.testing.assert_array_equal(column(dataset, "action"), actions)
    state = np.concatenate([low["agent_pos"] for _, low in recorded]).astype(np.float32)
    np.testing.assert_array_equal(column(dataset, "observation.state"), state)
    images = np.concatenate([low["image"] for _, low in recorded])
    stored = (column(dataset, f"observation.images.{CAMERA}") * 255).round().transpose(0, 2, 3, 1)
    np.testing.assert_array_equal(stored.astype(np.uint8), images)


def test_rerendering_from_states_matches_the_rollouts_observations(tmp_path, rollouts):
    task_name, recorded = rollouts
    source = write(tmp_path / "low_dim.hdf5", task_name, [states_only(demo) for demo, _ in recorded])
    options = ConvertOptions(cameras=(CAMERA, "robot0_eye_in_hand"), image_size=SIZE)
    convert(RobomimicHdf5(), source, tmp_path / "out", options, progress=False)
    dataset = load(tmp_path / "out")
    state = np.concatenate([low["agent_pos"] for _, low in recorded])
    np.testing.assert_allclose(column(dataset, "observation.state"), state, atol=1e-6)
    objects = np.concatenate([low["object"] for _, low in recorded])
    np.testing.assert_allclose(column(dataset, "observation.environment_state"), objects, atol=1e-5)
    images = np.concatenate([low["image"] for _, low in recorded]).astype(np.float64)
    rendered = column(dataset, f"observation.images.{CAMERA}").transpose(0, 2, 3, 1) * 255
    assert np.abs(rendered - images).mean() <= IMAGE_TOLERANCE
    assert column(dataset, "observation.images.robot0_eye_in_hand").shape == (9, 3, *SIZE)


def test_filter_key_and_episode_limit_choose_the_demos(tmp_path):
    demos = [record("lift", length=3 + i, seed=i, images=False)[0] for i in range(3)]
    source = write(
        tmp_path / "lift.hdf5", "lift", demos, masks={"train": ["demo_0", "demo_2"], "valid": ["demo_1"]}
    )
    base = dict(cameras=(), image_size=SIZE)
    summary = convert(RobomimicHdf5(), source, tmp_path / "train", ConvertOptions(filter_key="train", **base),
                      progress=False)  # fmt: skip
    assert (summary.episodes, summary.frames) == (2, 3 + 5)
    summary = convert(RobomimicHdf5(), source, tmp_path / "first", ConvertOptions(max_episodes=1, **base),
                      progress=False)  # fmt: skip
    assert (summary.episodes, summary.frames) == (1, 3)
    with pytest.raises(
        ConversionError, match=r"lift.hdf5: no 'mask/test'; its filter keys are \['train', 'valid'\]"
    ):
        convert(
            RobomimicHdf5(), source, tmp_path / "x", ConvertOptions(filter_key="test", **base), progress=False
        )


@pytest.fixture(scope="module")
def lift_demo():
    return record("lift", length=3, seed=0)[0]


def _edit(path: Path, edit) -> None:
    with h5py.File(path, "a") as file:
        edit(file)


def _env_name(name: str):
    return lambda file: file["data"].attrs.__setitem__("env_args", json.dumps({"env_name": name, "type": 1}))


# (edit, whether the demo stores its observations, the error)
BROKEN = {
    "not-robomimic": (lambda f: f["data"].attrs.__delitem__("env_args"), False,
                      r"'data' has no attribute 'env_args'; not a robomimic"),
    "unknown-env": (_env_name("Stack"), False, r"env_name is 'Stack'; the robomimic tasks are \['ToolHang'"),
    "missing-states": (lambda f: f.__delitem__("data/demo_0/states"), False,
                       r"dataset 'data/demo_0/states' is missing"),
    "wrong-action-size": (_env_name("TwoArmTransport"), False,
                          r"'data/demo_0/actions' has 7 values per frame; TwoArmTransport \(env_args\) "
                          "has 14"),
    "states-of-another-task": (_env_name("ToolHang"), False,
                               r"'data/demo_0/states' has 32 values per frame; a ToolHang env has 58"),
    "obs-of-another-task": (_env_name("ToolHang"), True,
                            r"'data/demo_0/obs/object' has 10 values; ToolHang has 44"),
    "missing-obs-key": (lambda f: f["data/demo_0/obs"].__delitem__("object"), True,
                        r"'data/demo_0/obs' has no \['object'\]"),
}  # fmt: skip


# The Lift XML does not load into a ToolHang env either: the fallback's warning comes before the refusal.
@pytest.mark.filterwarnings("ignore::lerobot_meat.datasets.convert.robomimic.RobosuiteVersionWarning")
@pytest.mark.parametrize(("edit", "stored", "message"), BROKEN.values(), ids=list(BROKEN))
def test_broken_files_are_refused_naming_the_file_and_key(tmp_path, lift_demo, edit, stored, message):
    source = write(tmp_path / "bad.hdf5", "lift", [lift_demo if stored else states_only(lift_demo)])
    _edit(source, edit)
    options = ConvertOptions(cameras=(CAMERA,), image_size=SIZE)
    with pytest.raises(ConversionError, match=rf"bad.hdf5: .*{message}"):
        convert(RobomimicHdf5(), source, tmp_path / "out", options, progress=False)
    assert not (tmp_path / "out").exists()


def test_an_aloha_file_is_not_a_robomimic_dataset(tmp_path):
    aloha_hdf5.write_episode(tmp_path / "episode_0.hdf5", np.zeros((2, 14)), np.zeros((2, 14)), {})
    with pytest.raises(ConversionError, match="episode_0.hdf5: no 'data' group; not a robomimic dataset"):
        convert(RobomimicHdf5(), tmp_path / "episode_0.hdf5", tmp_path / "out", progress=False)


def test_an_xml_that_does_not_load_falls_back_to_a_fresh_env_and_says_so(tmp_path, lift_demo):
    """Like a robosuite 1.4 file in 1.5: the XML names meshes that are not there, the states still fit."""
    broken = lift_demo.model_file.replace("robot0_link0", "robot0_link0_renamed_in_1_4", 1)
    broken = broken.replace('file="', 'file="/missing/', 1)
    old = Demo(lift_demo.actions, lift_demo.states, broken, {})
    source = write(tmp_path / "old.hdf5", "lift", [old, old], env_version="1.4.1")
    with pytest.warns(RobosuiteVersionWarning) as caught:
        convert(RobomimicHdf5(), source, tmp_path / "out", ConvertOptions(cameras=(), image_size=SIZE),
                progress=False)  # fmt: skip
    # Said once per file: its other demos go straight into the fresh env.
    assert len(caught) == 1 and "old.hdf5: 'demo_0' model_file does not load" in str(caught[0].message)
    reference = tmp_path / "reference.hdf5"
    write(reference, "lift", [states_only(lift_demo)] * 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RobosuiteVersionWarning)  # the intact XML loads
        convert(RobomimicHdf5(), reference, tmp_path / "ref", ConvertOptions(cameras=(), image_size=SIZE),
                progress=False)  # fmt: skip
    np.testing.assert_allclose(column(load(tmp_path / "out"), "observation.state"),
                               column(load(tmp_path / "ref"), "observation.state"), atol=1e-6)  # fmt: skip


def test_an_interrupted_conversion_leaves_nothing_that_loads(tmp_path, lift_demo, monkeypatch):
    source = write(tmp_path / "lift.hdf5", "lift", [states_only(lift_demo)] * 3)
    real = convert_module._episode_frames
    calls = {"n": 0}

    def interrupt_on_second(*args):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("simulated Ctrl-C")
        return real(*args)

    monkeypatch.setattr(convert_module, "_episode_frames", interrupt_on_second)
    with pytest.raises(KeyboardInterrupt):
        convert(RobomimicHdf5(), source, tmp_path / "out", ConvertOptions(image_size=SIZE), progress=False)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()
    with pytest.raises(Exception):  # noqa: B017 - whatever LeRobot raises, nothing loads
        load(tmp_path / "out")


def test_worker_threads_rerender_the_same_dataset(tmp_path, lift_demo):
    source = write(tmp_path / "lift.hdf5", "lift", [states_only(lift_demo)] * 3)
    options = ConvertOptions(image_size=SIZE)
    convert(RobomimicHdf5(), source, tmp_path / "serial", options, progress=False)
    convert(RobomimicHdf5(), source, tmp_path / "parallel", options, num_workers=2, progress=False)
    for key in ("observation.state", f"observation.images.{CAMERA}"):
        np.testing.assert_array_equal(column(load(tmp_path / "serial"), key),
                                      column(load(tmp_path / "parallel"), key))  # fmt: skip


@pytest.mark.slow
def test_convert_train_and_evaluate_with_lerobots_commands(tmp_path):
    """A user's path: lerobot-meat-convert, lerobot-train --policy.type=meat, then lerobot-eval
    --env.type=robomimic, whose agent_pos must fit the converted observation.state."""
    source = write(
        tmp_path / "tool_hang.hdf5",
        "tool_hang",
        [record("tool_hang", 6, i, images=False)[0] for i in range(2)],
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    bin_dir = Path(sys.executable).parent

    def run(*cmd: str) -> str:
        result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{(result.stdout + result.stderr)[-4000:]}"
        return result.stdout + result.stderr

    data = tmp_path / "data"
    run(sys.executable, "-m", "lerobot_meat.datasets.convert", "--format=robomimic", f"--source={source}",
        f"--dataset.root={data}", "--filter_key=train", "--image_height=32", "--image_width=32",
        "--progress=false")  # fmt: skip
    run(str(bin_dir / "lerobot-train"), "--policy.type=meat", *TINY_POLICY_FLAGS,
        "--dataset.repo_id=local/data",
        f"--dataset.root={data}", f"--output_dir={tmp_path / 'train'}", "--steps=2", "--save_freq=2",
        "--batch_size=2", "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false",
        *tracking_off_flags())  # fmt: skip
    checkpoint = tmp_path / "train" / "checkpoints" / "000002" / "pretrained_model"
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["input_features"]["observation.state"]["shape"] == [9]
    assert config["input_features"][f"observation.images.{CAMERA}"]["shape"] == [3, 32, 32]
    run(str(bin_dir / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=robomimic",
        "--env.task=ToolHang", "--env.observation_height=32", "--env.observation_width=32",
        "--env.environment_state=true", "--env.visualization_height=32", "--env.visualization_width=32",
        "--env.episode_length=4", "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}")  # fmt: skip
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert info["per_task"][0]["metrics"]["successes"] == [False]
