"""The minari format: a tiny D4RL-style Kitchen dataset, written here with Minari from scripted Kitchen steps
replayed in gymnasium-robotics' own FrankaKitchen-v1, converts state-only and with a re-rendered camera, with
the env's observation layout and the subtask phases; missing, foreign and broken datasets are refused."""

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import gymnasium_robotics
import h5py
import minari
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from minari.data_collector.episode_buffer import EpisodeBuffer

from helpers import TINY_POLICY_FLAGS
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.datasets.convert import ConversionError, ConvertOptions, get_source_format
from lerobot_meat.datasets.convert.cli import main
from lerobot_meat.datasets.convert.convert import convert
from lerobot_meat.datasets.scripted.kitchen import run_scripted_kitchen_episode
from lerobot_meat.envs.franka_kitchen import FrankaKitchenEnv
from lerobot_meat.tasks import KITCHEN_COMPLETE_TASKS

DATASET_ID = "D4RL/kitchen/tiny-v2"
SIZE = (48, 64)
CAMERA = "overview"
# Frames are re-rendered from the recorded (noisy) joint observations, the env rendered the true joints: a
# few pixels differ by a few levels; one step of the arm's motion differs by much more.
IMAGE_TOLERANCE = 0.5  # mean absolute difference, in gray levels

gymnasium.register_envs(gymnasium_robotics)


@dataclass
class RecordedEpisode:
    """What the test knows of one written episode, from the envs themselves (not from the converter)."""

    observation: np.ndarray  # (T+1, 59) gymnasium-robotics' observation
    actions: np.ndarray  # (T, 9)
    completion_steps: dict[str, int]  # from FrankaKitchen-v1's info["step_task_completions"]
    agent_pos: np.ndarray  # (T, 9) what the franka_kitchen env gave a policy before each action
    environment_state: np.ndarray  # (T, 21)
    phases: list[int]  # the scripted recorder's phase labels
    pixels: np.ndarray | None  # (T, H, W, 3) the franka_kitchen env's overview camera, when rendered


def _stack(items: list):
    if isinstance(items[0], dict):
        return {key: _stack([item[key] for item in items]) for key in items[0]}
    return np.stack(items)


def record(seed: int, steps: int, camera: bool) -> tuple[EpisodeBuffer, RecordedEpisode]:
    """Script `steps` Kitchen steps in the franka_kitchen env, then replay its actions in FrankaKitchen-v1
    (same seed, so the same noise) as D4RL recorded its demos, into a Minari episode buffer."""
    ours = FrankaKitchenEnv(cameras=(CAMERA,) if camera else (), observation_height=SIZE[0],
                            observation_width=SIZE[1])  # fmt: skip
    scripted = run_scripted_kitchen_episode(ours, seed, steps)
    ours.close()
    env = gymnasium.make("FrankaKitchen-v1", tasks_to_complete=list(KITCHEN_COMPLETE_TASKS))
    observation, _ = env.reset(seed=seed)
    observations, rewards, completions = [observation], [], {}
    for t, action in enumerate(scripted.actions):
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        for task in info["step_task_completions"]:
            completions.setdefault(task, t)
    env.close()
    n = len(scripted.actions)
    buffer = EpisodeBuffer(id=None, seed=seed, observations=_stack(observations),
                           actions=np.stack(scripted.actions), rewards=rewards, terminations=[False] * n,
                           truncations=[False] * (n - 1) + [True], infos={})  # fmt: skip
    return buffer, RecordedEpisode(
        observation=buffer.observations["observation"],
        actions=buffer.actions,
        completion_steps=completions,
        agent_pos=np.stack([obs["agent_pos"] for obs in scripted.observations]),
        environment_state=np.stack([obs["environment_state"] for obs in scripted.observations]),
        phases=scripted.phases,
        pixels=np.stack([obs["pixels"][CAMERA] for obs in scripted.observations]) if camera else None,
    )


@pytest.fixture(scope="module")
def kitchen(tmp_path_factory) -> tuple[Path, list[RecordedEpisode]]:
    """A Minari root with `D4RL/kitchen/tiny-v2`: a short episode (with camera frames to compare with) and
    one long enough for the scripted robot to open the microwave."""
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        recorded = [record(1, 8, camera=True), record(0, 90, camera=False)]
        env = gymnasium.make("FrankaKitchen-v1", tasks_to_complete=list(KITCHEN_COMPLETE_TASKS))
        minari.create_dataset_from_buffers(DATASET_ID, [buffer for buffer, _ in recorded], env=env.spec,
                                           algorithm_name="scripted", author="test", author_email="test",
                                           description="scripted Kitchen steps")  # fmt: skip
        env.close()
    assert recorded[1][1].completion_steps.get("microwave") is not None  # the long episode opens it
    return root, [episode for _, episode in recorded]


def load(root: Path) -> LeRobotDataset:
    return LeRobotDataset("local/converted", root=root)


def column(dataset: LeRobotDataset, key: str) -> np.ndarray:
    return np.stack([np.asarray(value) for value in dataset.hf_dataset[key]])


def test_state_only_conversion_has_the_envs_observation_layout_and_subtask_phases(
    tmp_path, kitchen, monkeypatch
):
    root, episodes = kitchen
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    summary = convert(get_source_format("minari"), Path(DATASET_ID), tmp_path / "out", progress=False)
    assert (summary.episodes, summary.frames, summary.cameras, summary.fps) == (2, 98, [], 12)
    dataset = load(tmp_path / "out")
    assert not dataset.meta.camera_keys
    assert dataset.meta.features["phase_index"]["names"] == list(KITCHEN_COMPLETE_TASKS)
    index = column(dataset, "episode_index")
    for number, episode in enumerate(episodes):
        rows = index == number
        # The franka_kitchen env's own observation keys, frame for frame.
        np.testing.assert_allclose(column(dataset, "observation.state")[rows], episode.agent_pos, atol=1e-6)
        np.testing.assert_allclose(column(dataset, "observation.environment_state")[rows],
                                   episode.environment_state, atol=1e-6)  # fmt: skip
        np.testing.assert_allclose(column(dataset, "action")[rows], episode.actions, atol=1e-6)
        # The phases are the scripted recorder's, whose completions FrankaKitchen-v1 reported itself.
        phases = column(dataset, "phase_index")[rows].ravel()
        assert phases.tolist() == episode.phases
        stages = column(dataset, "reward_stage")[rows].ravel()
        step = episode.completion_steps.get("microwave")
        if step is None:
            assert set(phases) == {0} and set(stages) == {0}
        else:
            assert set(phases[: step + 1]) == {0} and set(phases[step + 1 :]) == {1}
            assert set(stages[: step + 1]) == {0} and set(stages[step + 1 :]) == {1}


def test_a_camera_is_rerendered_from_the_recorded_states(tmp_path, kitchen, monkeypatch):
    root, episodes = kitchen
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    options = ConvertOptions(cameras=(CAMERA,), image_size=SIZE, max_episodes=1)
    convert(get_source_format("minari"), Path(DATASET_ID), tmp_path / "out", options, progress=False)
    dataset = load(tmp_path / "out")
    key = f"observation.images.{CAMERA}"
    assert dataset.meta.features[key]["shape"] == (*SIZE, 3)
    frames = np.stack(
        [(dataset[i][key].numpy().transpose(1, 2, 0) * 255).round() for i in range(len(dataset))]
    )
    expected = episodes[0].pixels.astype(float)
    assert frames.shape == expected.shape
    difference = np.abs(frames - expected).mean(axis=(1, 2, 3))
    assert difference.max() < IMAGE_TOLERANCE, difference
    # The arm moves every step: a frame rendered from the next state would not match.
    shifted = np.abs(frames[1:] - expected[:-1]).mean(axis=(1, 2, 3))
    assert shifted.min() > IMAGE_TOLERANCE, shifted


def test_the_command_finds_the_id_under_minari_root_or_takes_a_dataset_folder(tmp_path, kitchen, monkeypatch,
                                                                               capsys):  # fmt: skip
    root, _ = kitchen
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    assert main(["--format=minari", f"--source={DATASET_ID}", f"--dataset.root={tmp_path / 'a'}",
                 f"--minari_root={root}", "--dataset.num_episodes=1", "--progress=false"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert json.loads(out[: out.rindex("}") + 1])["frames"] == 8
    assert main(["--format=minari", f"--source={root / DATASET_ID}", f"--dataset.root={tmp_path / 'b'}",
                 "--progress=false", "--dataset.single_task=open the microwave"]) == 0  # fmt: skip
    assert load(tmp_path / "b").meta.total_episodes == 2


def test_a_missing_dataset_gives_the_download_command(tmp_path, capsys):
    code = main(["--format=minari", "--source=D4RL/kitchen/complete-v2", f"--dataset.root={tmp_path / 'out'}",
                 f"--minari_root={tmp_path / 'root'}", "--progress=false"])  # fmt: skip
    assert code == 2
    error = capsys.readouterr().err
    assert "minari download D4RL/kitchen/complete-v2" in error and str(tmp_path / "root") in error
    assert not (tmp_path / "out").exists()


def test_a_dataset_of_another_env_is_refused_naming_the_kitchen(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "root"))
    env = gymnasium.make("CartPole-v1")
    observation, _ = env.reset(seed=0)
    observations, actions = [observation], []
    for _ in range(4):
        actions.append(env.action_space.sample())
        observations.append(env.step(actions[-1])[0])
    buffer = EpisodeBuffer(observations=np.stack(observations), actions=np.stack(actions), rewards=[1.0] * 4,
                           terminations=[False] * 4, truncations=[False] * 3 + [True], infos={})  # fmt: skip
    minari.create_dataset_from_buffers("test/cartpole/random-v0", [buffer], env=env, algorithm_name="random",
                                       author="test", author_email="test", description="random")  # fmt: skip
    with pytest.raises(ConversionError, match="'CartPole-v1'.*converts FrankaKitchen-v1"):
        convert(
            get_source_format("minari"), Path("test/cartpole/random-v0"), tmp_path / "out", progress=False
        )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda f: f["episode_0/observations"].__delitem__("observation"),
            "episode_0/observations/observation",
        ),
        (lambda f: f["episode_1/actions"].__setitem__((3, 2), np.nan), "episode_1/actions' has NaN"),
    ],
    ids=["missing-observation", "nan-action"],
)
def test_broken_episodes_are_refused_naming_the_file_and_key(tmp_path, kitchen, edit, message):
    root, _ = kitchen
    copy = tmp_path / "tiny-v2"
    shutil.copytree(root / DATASET_ID, copy)
    with h5py.File(copy / "data" / "main_data.hdf5", "a") as file:
        edit(file)
    with pytest.raises(ConversionError, match="main_data.hdf5") as error:
        convert(get_source_format("minari"), copy, tmp_path / "out", progress=False)
    assert message in str(error.value)
    assert not (tmp_path / "out").exists()


def test_an_unknown_camera_is_refused_naming_the_kitchens_cameras(tmp_path, kitchen):
    root, _ = kitchen
    with pytest.raises(ConversionError, match="cameras \\['top'\\].*overview"):
        convert(get_source_format("minari"), root / DATASET_ID, tmp_path / "out",
                ConvertOptions(cameras=("top",)), progress=False)  # fmt: skip


@pytest.mark.slow
def test_convert_train_and_evaluate_with_lerobots_commands(tmp_path, kitchen):
    """A user's path: lerobot-meat-convert, lerobot-train --policy.type=meat, lerobot-eval
    --env.type=franka_kitchen, whose observations must fit the converted features."""
    root, _ = kitchen
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "MINARI_DATASETS_PATH": str(root)}  # fmt: skip
    bin_dir = Path(sys.executable).parent

    def run(*cmd: str) -> str:
        result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{(result.stdout + result.stderr)[-4000:]}"
        return result.stdout + result.stderr

    data = tmp_path / "data"
    run(
        sys.executable,
        "-m",
        "lerobot_meat.datasets.convert",
        "--format=minari",
        f"--source={DATASET_ID}",
        f"--dataset.root={data}",
        "--progress=false",
    )
    run(str(bin_dir / "lerobot-train"), "--policy.type=meat", *TINY_POLICY_FLAGS,
        "--dataset.repo_id=local/data", f"--dataset.root={data}", f"--output_dir={tmp_path / 'train'}",
        "--steps=2", "--save_freq=2", "--batch_size=2", "--num_workers=0", "--policy.device=cpu",
        "--policy.push_to_hub=false", *tracking_off_flags())  # fmt: skip
    checkpoint = tmp_path / "train" / "checkpoints" / "000002" / "pretrained_model"
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["input_features"]["observation.state"]["shape"] == [9]
    assert config["input_features"]["observation.environment_state"]["shape"] == [21]
    run(str(bin_dir / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=franka_kitchen",
        "--env.episode_length=4", "--env.visualization_height=48", "--env.visualization_width=64",
        "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}")  # fmt: skip
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
