"""Record scripted ALOHA demonstrations as a LeRobotDataset.

Each episode: the task's scripted policy runs in the end-effector simulation (`policies`), and its joint
trajectory is replayed in the joint-space task (`envs.aloha_fast.AlohaFastEnv`, gym-aloha's own physics and
rewards) reset with the same seed; the replay's observations are what gets recorded. Per frame the dataset
holds what the `ObservationSpec` asks for (cameras, `observation.state`, optionally
`observation.environment_state`), `action`, the reward stage reached so far (`reward_stage`) and the
script's phase (`phase_index`; the phase names are that feature's `names` and are in `scripted_summary.json`).

The dataset is written to `<root>.partial` and renamed to `<root>` only once it is complete, so an interrupted
run never leaves a dataset that loads as complete.
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from tqdm import tqdm

from lerobot_meat.datasets.scripted.aloha import SCRIPTS
from lerobot_meat.datasets.scripted.aloha_episode import run_scripted_episode
from lerobot_meat.datasets.scripted.options import check_recording_options
from lerobot_meat.datasets.writing import writing_dataset
from lerobot_meat.envs.aloha_fast import AlohaFastEnv
from lerobot_meat.extras import missing_extra
from lerobot_meat.observation import ENV_STATE_KEY, IMAGE_KEY_PREFIX, STATE_KEY, ObservationSpec
from lerobot_meat.tasks import TaskSpec, get_task

try:
    from gym_aloha.constants import ACTIONS, JOINTS
except ImportError as error:
    raise missing_extra("aloha", error) from error


@dataclass
class RecordingConfig:
    """What to record.

    Attributes:
        task: A registered task with a script (`lerobot_meat.tasks`).
        root: Where the dataset goes (it must not exist unless `overwrite`).
        observation: What is recorded of each frame; use the spec the policy will be evaluated with.
        episode_length: Control steps per episode; None means the task's demonstration length.
        seed: Episode i is reset with seed + i.
        only_success: Keep only episodes that reach the task's last reward stage.
    """

    task: str
    root: Path
    num_episodes: int = 50
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    episode_length: int | None = None
    seed: int = 0
    only_success: bool = False
    overwrite: bool = False
    repo_id: str | None = None

    def __post_init__(self):
        self.root = Path(self.root)
        if self.task not in SCRIPTS:
            raise ValueError(f"--task must be one of {sorted(SCRIPTS)}, got {self.task!r}")
        check_recording_options(self)

    @property
    def spec(self) -> TaskSpec:
        return get_task(self.task)

    @property
    def length(self) -> int:
        return self.episode_length or self.spec.demo_length


def dataset_features(cfg: RecordingConfig) -> dict:
    features = cfg.observation.dataset_features(cfg.spec)
    features[STATE_KEY]["names"] = list(JOINTS)
    features.update(
        {
            "action": {"dtype": "float32", "shape": (cfg.spec.action_size,), "names": list(ACTIONS)},
            "reward_stage": {"dtype": "int64", "shape": (1,), "names": None},
            # the feature's names are the phase names, so tools can label phase_index without this module
            "phase_index": {"dtype": "int64", "shape": (1,), "names": list(cfg.spec.phase_names)},
        }
    )
    return features


def record_scripted_dataset(cfg: RecordingConfig) -> dict:
    """Record `cfg.num_episodes` scripted episodes; returns the summary also written to
    `<root>/scripted_summary.json`."""
    phase_names = list(cfg.spec.phase_names)
    observation = cfg.observation
    env = AlohaFastEnv(
        cfg.task,
        cameras=tuple(observation.cameras),
        observation_height=observation.image_height,
        observation_width=observation.image_width,
        environment_state=observation.environment_state,
        shadows=observation.shadows,
    )
    episodes = []
    try:
        with writing_dataset(
            cfg.root, cfg.repo_id, fps=cfg.spec.fps, features=dataset_features(cfg), robot_type="aloha"
        ) as dataset:
            for index in tqdm(range(cfg.num_episodes), desc=f"scripted {cfg.task}", unit="episode"):
                seed = cfg.seed + index
                scripted = run_scripted_episode(cfg.task, seed, cfg.length)
                max_stage = _replay_into(dataset, env, scripted, phase_names, cfg)
                success = max_stage == cfg.spec.max_stage
                keep = success or not cfg.only_success
                if keep:
                    dataset.save_episode()
                else:
                    dataset.clear_episode_buffer()
                episodes.append(
                    {
                        "seed": seed,
                        "rollout_success": scripted.success,
                        "max_reward": int(max_stage),
                        "success": success,
                        "saved": keep,
                    }
                )
            summary = {
                "task": cfg.task,
                "n_episodes": len(episodes),
                "n_success": sum(e["success"] for e in episodes),
                "n_saved": sum(e["saved"] for e in episodes),
                "success_rate": sum(e["success"] for e in episodes) / len(episodes),
                "n_rollout_success": sum(e["rollout_success"] for e in episodes),
                "phase_names": phase_names,
                "episodes": episodes,
                "config": {
                    key: str(value) if isinstance(value, Path) else value
                    for key, value in asdict(cfg).items()
                },
            }
            if summary["n_saved"] == 0:
                raise RuntimeError(
                    f"no episode was saved ({summary['n_success']} successes); nothing to write"
                )
            (dataset.root / "scripted_summary.json").write_text(json.dumps(summary, indent=2))
    finally:
        env.close()
    return summary


def _replay_into(dataset: LeRobotDataset, env: AlohaFastEnv, scripted, phase_names, cfg) -> int:
    """Replay a scripted joint trajectory in the joint-space env, adding one frame per step."""
    observation, _ = env.reset(seed=scripted.seed)
    stage = 0
    for action, phase in zip(scripted.joint_actions, scripted.phases, strict=True):
        frame = {
            STATE_KEY: observation["agent_pos"].astype(np.float32),
            "action": action.astype(np.float32),
            "reward_stage": np.array([stage], dtype=np.int64),
            "phase_index": np.array([phase_names.index(phase)], dtype=np.int64),
            "task": cfg.spec.instruction,
        }
        for camera in cfg.observation.cameras:
            frame[IMAGE_KEY_PREFIX + camera] = observation["pixels"][camera]
        if cfg.observation.environment_state:
            frame[ENV_STATE_KEY] = observation["environment_state"].astype(np.float32)
        dataset.add_frame(frame)
        observation, reward, _, _, _ = env.step(action)
        stage = max(stage, int(reward))
    return stage
