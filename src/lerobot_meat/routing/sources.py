"""Where routing records come from: replay over a LeRobotDataset, or live rollouts in simulation.

Both run the policy through LeRobot's own pipeline: the checkpoint's saved pre/post processors
(`make_pre_post_processors(..., pretrained_path=...)`, as lerobot-eval loads them) and, for simulation,
`lerobot.envs.factory.make_env` + `make_env_pre_post_processors` and lerobot-eval's own `rollout()` loop.
The recorder is aligned with each policy call by a thin policy wrapper, so no LeRobot code is repeated here.
"""

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn
from tqdm.auto import tqdm

from lerobot_meat.compat import only_vector_env
from lerobot_meat.routing.gripper_phases import (
    GRIPPER_KEY,
    gripper_cycle_names,
    gripper_cycle_phases,
    gripper_index,
)
from lerobot_meat.routing.recorder import RoutingRecorder, StepContext
from lerobot_meat.tasks import find_task

# Columns a dataset may use for a per-frame phase label, in order of preference. A reward-stage column is
# the fallback (its stages are then the phases).
PHASE_COLUMNS = ("phase_index", "phase", "phase_id", "task_phase", "reward_stage", "stage")
INFO_STAGE_KEYS = ("reward_stage", "stage")


@dataclass
class LoadedPolicy:
    """A policy with the processors it was trained with."""

    policy: nn.Module
    preprocessor: object
    postprocessor: object
    path: str
    label: str = ""
    config: dict = field(default_factory=dict)


class PolicyPathError(ValueError):
    """A `--policy.path` that is not a MEAT checkpoint; the message is one line that says why."""


class DatasetFlagError(ValueError):
    """Dataset options that do not fit the dataset or each other; the message is one line that says why."""


def _looks_like_hub_id(path: str) -> bool:
    return path.count("/") == 1 and not path.startswith((".", "/", "~")) and "\\" not in path


def load_policy(path: str, device: str = "cpu", policy_type: str | None = "meat") -> LoadedPolicy:
    """Load a checkpoint dir or Hub id the way lerobot-eval does (config, policy class, saved processors).

    Args:
        path: `.../checkpoints/<step>/pretrained_model` or a Hub repo id (offline: from the HF cache).
        device: torch device for the policy and the preprocessor's device step.
        policy_type: The policy type the caller needs ("meat": only MEAT has routing to record), or None
            for any.

    Raises:
        PolicyPathError: `path` is a missing directory, a directory without a config, an unknown Hub id,
            a checkpoint of another policy type than `policy_type`, or one whose weights file is truncated
            or does not match its config.
    """
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from lerobot_meat import CheckpointError  # also registers the "meat" policy type

    local = Path(path).expanduser()
    if local.is_dir() and not (local / "config.json").is_file():
        raise PolicyPathError(f"{path} has no config.json: expected a .../pretrained_model directory")
    if not local.exists() and not _looks_like_hub_id(str(path)):
        raise PolicyPathError(f"{path}: no such checkpoint directory")
    try:
        config = PreTrainedConfig.from_pretrained(path)
    except Exception as error:  # the Hub client's many error types: one line for all of them
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise PolicyPathError(f"{path}: cannot load a policy config ({message})") from error
    if policy_type is not None and config.type != policy_type:
        raise PolicyPathError(
            f"{path} is a {config.type!r} checkpoint; expected a {policy_type!r} checkpoint"
        )
    config.device = device
    try:
        policy = get_policy_class(config.type).from_pretrained(path, config=config)
    except CheckpointError as error:
        raise PolicyPathError(str(error)) from error
    policy.to(device)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        config,
        pretrained_path=path,
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    return LoadedPolicy(policy, preprocessor, postprocessor, str(path))


def _first_action(chunk: Tensor) -> Tensor:
    """(B, chunk, A) -> (B, A): the action a chunked policy executes first."""
    return chunk[:, 0]


def find_phase_column(features: dict, requested: str | None = None) -> str | None:
    """The dataset feature holding per-frame phase labels: `requested`, else the first of PHASE_COLUMNS."""
    if requested:
        if requested not in features:
            raise DatasetFlagError(f"dataset has no column {requested!r}; it has {sorted(features)}")
        return requested
    return next((name for name in PHASE_COLUMNS if name in features), None)


def phase_names_of(feature: dict, column: str) -> list[str] | None:
    """Phase names from a feature's `names` (when it lists more than one, they name the label values)."""
    names = feature.get("names")
    if isinstance(names, list) and len(names) > 1 and all(isinstance(n, str) for n in names):
        return names
    return None


def select_episodes(total: int, episodes: int | Sequence[int] | None) -> list[int]:
    """Episode indices: all of `total` (None), the first `episodes` (int), or the given ones, sorted."""
    if episodes is None:
        return list(range(total))
    if isinstance(episodes, int):
        return list(range(min(episodes, total)))
    return sorted(int(e) for e in episodes)


def replay_dataset(
    loaded: LoadedPolicy,
    repo_id: str,
    root: str | Path | None,
    episodes: int | Sequence[int] | None = None,
    max_steps: int | None = None,
    batch_size: int = 8,
    phase_column: str | None = None,
    phase_names: Sequence[str] | None = None,
    gripper_phases: bool = False,
    hidden_samples: int = 2000,
    seed: int = 0,
    progress_bar: bool = True,
    video_backend: str | None = None,
) -> tuple[RoutingRecorder, dict]:
    """Run the policy on every frame of some dataset episodes and record its routing.

    Each frame is one policy inference (`predict_action_chunk`) on that frame's observation; its record
    holds the raw robot state, the first predicted action (unnormalized by the postprocessor), the frame's
    progress in its episode and its phase label.

    Args:
        loaded: from `load_policy`.
        repo_id, root: the LeRobotDataset (offline: `root` must hold it).
        episodes: how many of the first episodes (int) or which episodes; None = all.
        max_steps: frames per episode at most (the first ones).
        batch_size: frames per forward pass.
        phase_column: per-frame label column (default: the first of PHASE_COLUMNS present, else none).
        phase_names: names of the label values (default: the feature's `names` when it lists them).
        gripper_phases: label frames by the gripper's grasp cycles instead (`gripper_phases.py`), for a
            dataset without a phase column; `observation.state` must name a `gripper.pos`.
        hidden_samples: tokens per layer whose hidden states are kept.
        video_backend: LeRobotDataset's video decoder ("pyav", "torchcodec"; default LeRobot's).

    Returns:
        The recorder (hooks already removed) and a dict describing the source.

    Raises:
        DatasetFlagError: `gripper_phases` together with `phase_column` or `phase_names`, or on a state
            without a `gripper.pos` in [0, 1].
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    if gripper_phases and (phase_column or phase_names):
        raise DatasetFlagError(
            "gripper phases are labelled and named by the grasp cycles: leave out the phase column/names"
        )
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    episode_ids = select_episodes(meta.total_episodes, episodes)
    dataset = LeRobotDataset(repo_id, root=root, episodes=episode_ids, video_backend=video_backend)
    column = None if gripper_phases else find_phase_column(dataset.features, phase_column)
    if phase_names is None and column is not None:
        phase_names = phase_names_of(dataset.features[column], column)
    # Only the index columns are read here (no image decoding) to pick the first `max_steps` frames.
    table = dataset.hf_dataset.select_columns(["frame_index"]).with_format("numpy")[:]
    frame_of = np.asarray(table["frame_index"]).reshape(-1)
    rows = np.flatnonzero(frame_of < max_steps) if max_steps else np.arange(len(frame_of))
    labels = None
    if gripper_phases:
        try:
            labels = _gripper_phase_labels(dataset)[rows]
        except ValueError as error:
            raise DatasetFlagError(str(error)) from None
        phase_names = gripper_cycle_names(int(labels.max()) + 1 if labels.size else 0)
    lengths = {int(e): int(meta.episodes[int(e)]["length"]) for e in episode_ids}

    policy = loaded.policy
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, rows.tolist()), batch_size=batch_size, shuffle=False, num_workers=0
    )
    recorder = RoutingRecorder(policy, hidden_samples=hidden_samples, seed=seed, phase_names=phase_names)
    done = 0  # frames replayed so far: the loader keeps the order of `rows`
    with recorder, torch.no_grad():
        for batch in tqdm(loader, desc=f"replay {repo_id}", unit="batch", disable=not progress_bar):
            n_frames = len(batch["frame_index"])
            states = batch.get("observation.state")
            if labels is not None:
                phases = torch.from_numpy(labels[done : done + n_frames])
            else:
                phases = batch[column].reshape(n_frames, -1)[:, 0] if column else torch.full((n_frames,), -1)
            done += n_frames
            contexts = [
                StepContext(
                    episode=int(batch["episode_index"][i]),
                    step=int(batch["frame_index"][i]),
                    phase=int(phases[i]),
                    state=None if states is None else states[i].numpy(),
                )
                for i in range(n_frames)
            ]
            observation = loaded.preprocessor(batch)
            recorder.begin_step(contexts)
            chunk = policy.predict_action_chunk(observation)
            recorder.end_step(loaded.postprocessor(_first_action(chunk)))
    recorder.lengths = lengths
    info = {
        "source": "dataset",
        "repo_id": repo_id,
        "root": None if root is None else str(root),
        "episodes": episode_ids,
        "frames": int(len(rows)),
        "phase_column": column,
        "phase_source": "gripper cycles" if gripper_phases else ("column" if column else None),
    }
    return recorder, info


def _gripper_phase_labels(dataset) -> np.ndarray:
    """(N,) the grasp-cycle phase of each of the dataset's frames, episode by episode (no image decoding).

    Raises:
        ValueError: no `gripper.pos` in `observation.state`, or one outside [0, 1] (0 open, 1 closed).
    """
    index = gripper_index(dataset.features["observation.state"].get("names"))
    table = dataset.hf_dataset.select_columns(["episode_index", "observation.state"]).with_format("numpy")[:]
    episode_of = np.asarray(table["episode_index"]).reshape(-1)
    closure = np.stack(table["observation.state"])[:, index]
    if closure.size and (closure.min() < 0 or closure.max() > 1):
        raise ValueError(
            f"gripper phases need observation.state's {GRIPPER_KEY!r} in [0, 1] (0 open, 1 closed), "
            f"got values in [{closure.min():.3g}, {closure.max():.3g}]"
        )
    labels = np.zeros(len(episode_of), dtype=np.int64)
    for episode in np.unique(episode_of):
        frames = np.flatnonzero(episode_of == episode)
        labels[frames] = gripper_cycle_phases(closure[frames])
    return labels


class _RecordingPolicy(nn.Module):
    """The policy as lerobot-eval's `rollout()` sees it, bracketing every `select_action` for the recorder.

    Only the three members `rollout()` uses are provided: `reset`, `select_action` and (if the policy has it)
    `use_original_modules`.
    """

    def __init__(self, policy: nn.Module, recorder: RoutingRecorder):
        super().__init__()
        self.policy = policy
        self.recorder = recorder
        self.episode = 0
        self.t = 0
        self.contexts: list[StepContext] = []

    def reset(self) -> None:
        self.policy.reset()
        self.t = 0
        self.contexts = []

    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        state = batch.get("observation.state")
        # The state reaching the policy is normalized; NN features are z-scored, so the affine map is moot.
        context = StepContext(
            episode=self.episode, step=self.t, state=None if state is None else state[0].float().cpu().numpy()
        )
        self.recorder.begin_step([context])
        action = self.policy.select_action(batch)
        if self.recorder.end_step():
            self.contexts.append(context)
        self.t += 1
        return action

    def __getattr__(self, name: str):
        if name == "use_original_modules":
            return getattr(self.policy, name)
        return super().__getattr__(name)


def _stage_names(task: str | None) -> list[str] | None:
    """The reward-stage names of a registered task (by name or gym id); None for any other task."""
    spec = find_task(task)
    return list(spec.stage_names) if spec is not None else None


def rollout_env(
    loaded: LoadedPolicy,
    env_cfg,
    n_episodes: int = 1,
    seed: int = 0,
    hidden_samples: int = 2000,
    progress_bar: bool = True,
) -> tuple[RoutingRecorder, dict]:
    """Roll the policy out in simulation with lerobot-eval's `rollout()` and record its routing.

    One env at a time (n_envs=1, so nothing runs past an episode's end). The phase of step t is the reward
    stage reached after step t-1 (0 at reset): `info["reward_stage"]` / `info["stage"]` when the env puts it
    there, otherwise the reward itself, which in gym-aloha is the stage (1 touch ... 4 success).

    Args:
        loaded: from `load_policy`.
        env_cfg: a LeRobot `EnvConfig` (any registered type; `episode_length` bounds each rollout).
        n_episodes: rollouts, seeded seed, seed + 1, ...

    Returns:
        The recorder (hooks removed) and a dict describing the source (with per-episode max reward).
    """
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.scripts.lerobot_eval import rollout

    envs = make_env(env_cfg, n_envs=1)
    vec_env = only_vector_env(envs)
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(env_cfg, loaded.policy.config)

    # rollout() returns rewards but not infos: keep each step's info to read a reward stage from it.
    infos: list[dict] = []
    original_step = vec_env.step

    def step_keeping_info(actions):
        result = original_step(actions)
        infos.append(result[4])
        return result

    vec_env.step = step_keeping_info
    recorder = RoutingRecorder(
        loaded.policy, hidden_samples=hidden_samples, seed=seed, phase_names=_stage_names(env_cfg.task)
    )
    wrapper = _RecordingPolicy(loaded.policy, recorder)
    lengths, max_rewards, successes = {}, [], []
    try:
        with recorder, torch.no_grad():
            for episode in tqdm(range(n_episodes), desc=f"rollouts {env_cfg.type}", disable=not progress_bar):
                wrapper.episode = episode
                infos.clear()
                result = rollout(
                    vec_env,
                    wrapper,
                    env_preprocessor,
                    env_postprocessor,
                    loaded.preprocessor,
                    loaded.postprocessor,
                    seeds=[seed + episode],
                )
                rewards = result["reward"][0].numpy()
                actions = result["action"][0].numpy()
                stages = _stages(rewards, infos)
                lengths[episode] = len(rewards)
                max_rewards.append(float(rewards.max()) if len(rewards) else float("nan"))
                successes.append(bool(result["success"][0].any()))
                for context in wrapper.contexts:
                    context.phase = int(stages[context.step - 1]) if context.step > 0 else 0
                    context.reward = float(rewards[context.step])
                    context.action = actions[context.step]
    finally:
        vec_env.step = original_step
        close_envs(envs)
    recorder.lengths = lengths
    info = {
        "source": "env",
        "env_type": env_cfg.type,
        "task": env_cfg.task,
        "episodes": n_episodes,
        "episode_length": int(getattr(env_cfg, "episode_length", 0) or 0),
        "seed": seed,
        "max_rewards": max_rewards,
        "successes": successes,
    }
    logging.info("rollouts done: max rewards %s", max_rewards)
    return recorder, info


def _stages(rewards: np.ndarray, infos: list[dict]) -> np.ndarray:
    """(T,) reward stage after each step: from the env's info when it reports one, else the reward."""
    stages = np.asarray(rewards, dtype=np.float64).copy()
    for t, info in enumerate(infos[: len(stages)]):
        for key in INFO_STAGE_KEYS:
            if isinstance(info, dict) and key in info:
                stages[t] = float(np.asarray(info[key]).reshape(-1)[0])
                break
    return np.clip(np.round(stages), 0, None).astype(np.int64)
