"""Record scripted MetaWorld demonstrations of one or several tasks as one LeRobotDataset.

MetaWorld ships an expert policy per task (`metaworld.policies.ENV_POLICY_MAP`); it acts on MetaWorld's own
observation in the `mw_state` env, whose observations are what gets recorded, as
`lerobot-eval --env.type=mw_state` will show them to a policy. Per frame: `observation.state` (4,),
`observation.environment_state` (35,, or 45 with the task code; left out on request when a camera is recorded,
which is what LeRobot's own `--env.type=metaworld` observes), the cameras asked for, `action` (4,), the
stage reached so far (`reward_stage`, 1 once the task has succeeded), the phase (`phase_index`: the expert's
gripper command, open or closed) and the frame's task string (the task's instruction: LeRobot's `task_index`
then tells the tasks apart). An episode ends a few steps after success or
at the episode length; only successful episodes are kept, and each task is attempted until it has
`num_episodes` of them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_meat.datasets.scripted.options import check_recording_options
from lerobot_meat.datasets.writing import writing_dataset
from lerobot_meat.envs.metaworld_state import MetaworldStateEnv, expert_policy
from lerobot_meat.observation import ENV_STATE_KEY, IMAGE_KEY_PREFIX, STATE_KEY, ObservationSpec
from lerobot_meat.tasks import METAWORLD_TASKS, TaskSpec, get_task, metaworld_task_name

# Steps recorded after the success flag: the policy's last motion, so a chunk near the end is not cut.
STEPS_AFTER_SUCCESS = 5
MAX_ATTEMPTS_PER_EPISODE = 3  # a task whose expert fails more often than this is refused, not recorded


def gripper_phase(action: np.ndarray) -> int:
    """A frame's phase (`TaskSpec.phase_names`): 1 when its action commands the gripper closed, else 0."""
    return int(action[3] > 0)


def metaworld_tasks() -> list[str]:
    """The registry's MetaWorld task names, in MT10's order."""
    return [metaworld_task_name(env_name) for env_name in METAWORLD_TASKS]


def _state_only() -> ObservationSpec:
    return ObservationSpec(cameras=[], environment_state=True, shadows=False)


@dataclass
class MetaworldRecordingConfig:
    """What to record.

    Attributes:
        tasks: Registered MetaWorld tasks ("metaworld_push", ...), each recorded `num_episodes` times.
        root: Where the dataset goes (it must not exist unless `overwrite`).
        num_episodes: Successful episodes per task.
        observation: Cameras, image size and whether the environment state is recorded (default: the state
            only). A recording needs the environment state or a camera: `agent_pos` alone shows no object.
        task_code: Append the task's one-hot code to `observation.environment_state` (which it needs).
        episode_length: Control steps at most per episode; None means the task's (400).
        seed: The seeds of task j's attempts are seed, seed + 1, ... (each task draws its own layouts).
    """

    tasks: tuple[str, ...]
    root: Path
    num_episodes: int = 50
    observation: ObservationSpec = field(default_factory=_state_only)
    task_code: bool = False
    episode_length: int | None = None
    seed: int = 0
    overwrite: bool = False
    repo_id: str | None = None

    def __post_init__(self):
        self.root = Path(self.root)
        known = metaworld_tasks()
        self.tasks = tuple(self.tasks)
        unknown = [task for task in self.tasks if task not in known]
        if unknown or not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"--tasks must be distinct MetaWorld tasks from {known}, got {list(self.tasks)}")
        if self.task_code and not self.observation.environment_state:
            raise ValueError(
                "--task_code=true appends to the environment state: it needs --environment_state=true"
            )
        check_recording_options(self)

    @property
    def spec(self) -> TaskSpec:
        return get_task(self.tasks[0])

    @property
    def length(self) -> int:
        return self.episode_length or self.spec.demo_length


def metaworld_features(observation: ObservationSpec, task_code: bool) -> dict:
    """LeRobotDataset features of a MetaWorld dataset: the `mw_state` env's observation."""
    spec = get_task(metaworld_tasks()[0])
    features = observation.dataset_features(spec)
    features[STATE_KEY]["names"] = list(spec.state_names)
    if task_code:
        features[ENV_STATE_KEY]["shape"] = (spec.env_state_size + len(METAWORLD_TASKS),)
    features.update(
        {
            "action": {"dtype": "float32", "shape": (spec.action_size,), "names": ["x", "y", "z", "gripper"]},
            "reward_stage": {"dtype": "int64", "shape": (1,), "names": None},
            "phase_index": {"dtype": "int64", "shape": (1,), "names": list(spec.phase_names)},
        }
    )
    return features


@dataclass
class ScriptedEpisode:
    frames: list[dict]
    success: bool
    success_step: int | None


def run_expert(env: MetaworldStateEnv, seed: int, length: int) -> ScriptedEpisode:
    """One episode of MetaWorld's expert for the env's task, reset with `seed`."""
    policy = expert_policy(env.env_name)
    observation, _ = env.reset(seed=seed)
    frames, success_step = [], None
    for step in range(length):
        action = np.clip(policy.get_action(env.metaworld_observation), -1.0, 1.0).astype(np.float32)
        frames.append({"observation": observation, "action": action, "stage": int(success_step is not None)})
        observation, _, _, truncated, info = env.step(action)
        if success_step is None and info["is_success"]:
            success_step = step
        if truncated or (success_step is not None and step >= success_step + STEPS_AFTER_SUCCESS):
            break
    return ScriptedEpisode(frames, success_step is not None, success_step)


def record_metaworld_dataset(cfg: MetaworldRecordingConfig) -> dict:
    """Record `cfg.num_episodes` successful scripted episodes of each task; returns the summary also written
    to `<root>/scripted_summary.json` (per task: attempts, the expert's success rate, episode lengths)."""
    observation = cfg.observation
    features = metaworld_features(observation, cfg.task_code)
    per_task = {}
    with writing_dataset(cfg.root, cfg.repo_id, fps=cfg.spec.fps, features=features) as dataset:
        progress = tqdm(total=cfg.num_episodes * len(cfg.tasks), desc="scripted metaworld", unit="episode")
        for task in cfg.tasks:
            env = MetaworldStateEnv(
                task,
                cameras=tuple(observation.cameras),
                observation_height=observation.image_height,
                observation_width=observation.image_width,
                environment_state=observation.environment_state,
                task_code=cfg.task_code,
            )
            instruction = get_task(task).instruction
            attempts, saved, lengths = [], 0, []
            try:
                while saved < cfg.num_episodes:
                    if len(attempts) >= MAX_ATTEMPTS_PER_EPISODE * cfg.num_episodes:
                        raise RuntimeError(
                            f"{task}: the expert succeeded in {saved} of {len(attempts)} attempts, fewer "
                            f"than {cfg.num_episodes}; nothing was written"
                        )
                    seed = cfg.seed + len(attempts)
                    episode = run_expert(env, seed, cfg.length)
                    attempts.append({"seed": seed, "success": episode.success, "steps": len(episode.frames)})
                    if not episode.success:
                        continue
                    for frame in episode.frames:
                        obs = frame["observation"]
                        row = {
                            STATE_KEY: obs["agent_pos"].astype(np.float32),
                            "action": frame["action"],
                            "reward_stage": np.array([frame["stage"]], dtype=np.int64),
                            "phase_index": np.array([gripper_phase(frame["action"])], dtype=np.int64),
                            "task": instruction,
                        }
                        if observation.environment_state:
                            row[ENV_STATE_KEY] = obs["environment_state"].astype(np.float32)
                        for camera in observation.cameras:
                            row[IMAGE_KEY_PREFIX + camera] = obs["pixels"][camera]
                        dataset.add_frame(row)
                    dataset.save_episode()
                    saved += 1
                    lengths.append(len(episode.frames))
                    progress.update()
            finally:
                env.close()
            per_task[task] = {
                "instruction": instruction,
                "n_attempts": len(attempts),
                "n_saved": saved,
                "success_rate": sum(a["success"] for a in attempts) / len(attempts),
                "median_steps": float(np.median(lengths)),
                "attempts": attempts,
            }
        progress.close()
        attempts = sum(t["n_attempts"] for t in per_task.values())
        saved = sum(t["n_saved"] for t in per_task.values())
        summary = {
            "tasks": list(cfg.tasks),
            # over every task, as the other recorders' summaries count (every success is saved here)
            "n_episodes": attempts,
            "n_success": saved,
            "n_saved": saved,
            "success_rate": saved / attempts,
            "per_task": per_task,
            "config": {
                key: str(value) if isinstance(value, Path) else value for key, value in asdict(cfg).items()
            },
        }
        (dataset.root / "scripted_summary.json").write_text(json.dumps(summary, indent=2))
    return summary
