"""Record scripted ALOHA demonstrations as a LeRobotDataset (`lerobot-meat-scripted`).

Each episode: the task's scripted policy runs in the end-effector simulation (`scripted_policies`), and its
joint trajectory is replayed in the joint-space task (`aloha_fast.FastAlohaEnv`, gym-aloha's own physics and
rewards) reset with the same seed; the replay's observations are what gets recorded. Per frame the dataset
holds the cameras asked for, `observation.state` (14), `action` (14), optionally
`observation.environment_state` (object poses), the reward stage reached so far (`reward_stage`) and the
script's phase (`phase_index`; the phase names are that feature's `names` and are in `scripted_summary.json`).

The dataset is written to `<root>.partial` and renamed to `<root>` only once it is complete, so an interrupted
run never leaves a dataset that loads as complete.
"""

import argparse
import json
import logging
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from gym_aloha.constants import ACTIONS, JOINTS
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from tqdm import tqdm

from lerobot_meat.aloha_fast import CAMERAS, FastAlohaEnv
from lerobot_meat.scripted_policies import SCRIPTS, run_scripted_episode

FPS = 50
TASK_STRINGS = {
    "transfer_cube": "Pick up the red cube with the right arm and hand it over to the left arm.",
    "insertion": "Pick up the peg and the socket and insert the peg into the socket in mid-air.",
}
ENV_STATE_SIZE = {"transfer_cube": 7, "insertion": 14}


@dataclass
class RecordingConfig:
    task: str
    root: Path
    num_episodes: int = 50
    cameras: list[str] = field(default_factory=lambda: ["top"])
    image_height: int = 480
    image_width: int = 640
    environment_state: bool = False
    episode_length: int | None = None  # None: the paper's (400 transfer cube, 500 insertion)
    seed: int = 0  # episode i uses seed + i
    only_success: bool = False
    overwrite: bool = False
    shadows: bool = True
    repo_id: str | None = None

    def __post_init__(self):
        self.root = Path(self.root)
        if self.task not in SCRIPTS:
            raise ValueError(f"--task must be one of {sorted(SCRIPTS)}, got {self.task!r}")
        unknown = [camera for camera in self.cameras if camera not in CAMERAS]
        if unknown:
            raise ValueError(f"--cameras entries must be in {list(CAMERAS)} (or 'none'), unknown: {unknown}")
        if self.num_episodes < 1:
            raise ValueError(f"--num-episodes must be >= 1, got {self.num_episodes}")
        if self.image_height < 1 or self.image_width < 1:
            raise ValueError("--image-height and --image-width must be >= 1")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"--episode-length must be >= 1, got {self.episode_length}")
        if self.root.exists() and not self.overwrite:
            raise FileExistsError(f"{self.root} already exists; pass --overwrite to replace it")
        if self.repo_id is None:
            self.repo_id = f"local/{self.root.name}"

    @property
    def length(self) -> int:
        return self.episode_length or SCRIPTS[self.task].nominal_length


def dataset_features(cfg: RecordingConfig) -> dict:
    features = {
        "observation.state": {"dtype": "float32", "shape": (14,), "names": list(JOINTS)},
        "action": {"dtype": "float32", "shape": (14,), "names": list(ACTIONS)},
        "reward_stage": {"dtype": "int64", "shape": (1,), "names": None},
        # the feature's names are the phase names, so tools can label phase_index without this module
        "phase_index": {"dtype": "int64", "shape": (1,), "names": SCRIPTS[cfg.task]().phase_names},
    }
    for camera in cfg.cameras:
        features[f"observation.images.{camera}"] = {
            "dtype": "image",
            "shape": (cfg.image_height, cfg.image_width, 3),
            "names": ["height", "width", "channels"],
        }
    if cfg.environment_state:
        size = ENV_STATE_SIZE[cfg.task]
        features["observation.environment_state"] = {"dtype": "float32", "shape": (size,), "names": None}
    return features


def record_scripted_dataset(cfg: RecordingConfig) -> dict:
    """Record `cfg.num_episodes` scripted episodes; returns the summary also written to
    `<root>/scripted_summary.json`."""
    partial = cfg.root.with_name(cfg.root.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    phase_names = SCRIPTS[cfg.task]().phase_names
    env = FastAlohaEnv(
        cfg.task,
        cameras=tuple(cfg.cameras),
        observation_height=cfg.image_height,
        observation_width=cfg.image_width,
        environment_state=cfg.environment_state,
        shadows=cfg.shadows,
    )
    episodes = []
    dataset = None
    try:
        dataset = LeRobotDataset.create(
            cfg.repo_id, fps=FPS, features=dataset_features(cfg), root=partial, robot_type="aloha",
            use_videos=False,
        )  # fmt: skip
        for index in tqdm(range(cfg.num_episodes), desc=f"scripted {cfg.task}", unit="episode"):
            seed = cfg.seed + index
            scripted = run_scripted_episode(cfg.task, seed, cfg.length)
            max_stage = _replay_into(dataset, env, scripted, phase_names, cfg)
            success = max_stage == 4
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
        dataset.finalize()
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
                key: str(value) if isinstance(value, Path) else value for key, value in asdict(cfg).items()
            },
        }
        if summary["n_saved"] == 0:
            raise RuntimeError(f"no episode was saved ({summary['n_success']} successes); nothing to write")
        (partial / "scripted_summary.json").write_text(json.dumps(summary, indent=2))
        if cfg.root.exists():
            shutil.rmtree(cfg.root)
        partial.rename(cfg.root)
    except BaseException:
        if dataset is not None:
            # Close LeRobot's writers first: they flush buffered metadata when closed or collected, which
            # would re-create files after the directory is removed.
            try:
                dataset.clear_episode_buffer()
                dataset.finalize()
            finally:
                del dataset
        shutil.rmtree(partial, ignore_errors=True)
        raise
    finally:
        env.close()
    return summary


def _replay_into(dataset: LeRobotDataset, env: FastAlohaEnv, scripted, phase_names, cfg) -> int:
    """Replay a scripted joint trajectory in the joint-space env, adding one frame per step."""
    observation, _ = env.reset(seed=scripted.seed)
    stage = 0
    for action, phase in zip(scripted.joint_actions, scripted.phases, strict=True):
        frame = {
            "observation.state": observation["agent_pos"].astype(np.float32),
            "action": action.astype(np.float32),
            "reward_stage": np.array([stage], dtype=np.int64),
            "phase_index": np.array([phase_names.index(phase)], dtype=np.int64),
            "task": TASK_STRINGS[cfg.task],
        }
        for camera in cfg.cameras:
            frame[f"observation.images.{camera}"] = observation["pixels"][camera]
        if cfg.environment_state:
            frame["observation.environment_state"] = observation["environment_state"].astype(np.float32)
        dataset.add_frame(frame)
        observation, reward, _, _, _ = env.step(action)
        stage = max(stage, int(reward))
    return stage


def parse_args(argv: list[str] | None = None) -> RecordingConfig:
    parser = argparse.ArgumentParser(prog="lerobot-meat-scripted", description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, choices=sorted(SCRIPTS))
    parser.add_argument("--root", required=True, type=Path, help="where to write the dataset")
    parser.add_argument("--num-episodes", type=int, default=50)
    parser.add_argument(
        "--cameras", default="top", help="comma-separated, from top,angle,front_close; or none"
    )
    parser.add_argument("--image-height", type=int, default=480)
    parser.add_argument("--image-width", type=int, default=640)
    parser.add_argument("--environment-state", action="store_true", help="also record object poses")
    parser.add_argument("--episode-length", type=int, default=None, help="default: 400 / 500 (paper Table 9)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument("--only-success", action="store_true", help="keep only episodes that reach reward 4")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    parser.add_argument("--no-shadows", action="store_true", help="render without shadows (faster on CPU)")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default: local/<root name>)")
    args = parser.parse_args(argv)
    cameras = (
        [] if args.cameras.strip().lower() == "none" else [c.strip() for c in args.cameras.split(",") if c]
    )
    try:
        return RecordingConfig(
            task=args.task, root=args.root, num_episodes=args.num_episodes, cameras=cameras,
            image_height=args.image_height, image_width=args.image_width,
            environment_state=args.environment_state, episode_length=args.episode_length, seed=args.seed,
            only_success=args.only_success, overwrite=args.overwrite, shadows=not args.no_shadows,
            repo_id=args.repo_id,
        )  # fmt: skip
    except (ValueError, FileExistsError) as error:
        parser.error(str(error))


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.WARNING)
    cfg = parse_args(argv)
    summary = record_scripted_dataset(cfg)
    print(
        f"{summary['task']}: {summary['n_success']}/{summary['n_episodes']} scripted episodes reached "
        f"reward 4 ({summary['success_rate']:.0%}); {summary['n_saved']} saved to {cfg.root}"
    )


if __name__ == "__main__":
    main()
