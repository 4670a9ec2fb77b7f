"""Can a policy tell MetaWorld's MT10 tasks apart from what the mw_state env observes, without a task code?

ACT and MEAT ignore the task string, so on a multi-task dataset a model knows its task only from the
observation. This runs MetaWorld's expert on every task, collects the frames' observations (`agent_pos` and
`environment_state`, 39 values, no task code) and fits two classifiers of the task from one frame: a
logistic regression and 1-nearest-neighbour, both on standardized values. Fitted on the frames of the episodes
of seeds `seed..seed+episodes-1`, scored on `--test_episodes` other seeds' frames (first frames apart: the
frame a policy starts from), with the confusion between tasks.

    .venv/bin/python benchmarks/metaworld_task_identity.py --episodes=20 --test_episodes=20 \\
        --output_dir=docs/benchmark_runs/metaworld_task_identity
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_meat.command_line import Command, CommandError
from lerobot_meat.reporting import format_value, markdown_table, write_json
from lerobot_meat.tasks import METAWORLD_TASKS, metaworld_task_name


@dataclass
class TaskIdentityConfig:
    tasks: list[str] = field(default_factory=lambda: [metaworld_task_name(name) for name in METAWORLD_TASKS])
    episodes: int = 20  # expert episodes per task to fit on
    test_episodes: int = 20  # expert episodes per task to score on, of other seeds
    seed: int = 0  # fit on seeds seed.., score on seeds seed + 100000..
    output_dir: Path | None = None  # task_identity.json and task_identity.md go here

    def __post_init__(self) -> None:
        known = [metaworld_task_name(name) for name in METAWORLD_TASKS]
        unknown = [task for task in self.tasks if task not in known]
        if unknown or len(self.tasks) < 2:
            raise ValueError(f"--tasks must be at least two of {known}, unknown: {unknown}")
        if self.episodes < 1 or self.test_episodes < 1:
            raise ValueError("--episodes and --test_episodes must be >= 1")


@dataclass
class TaskIdentity:
    tasks: list[str]
    frames_fit: int
    frames_test: int
    accuracy: dict[str, float]  # classifier -> share of test frames whose task it names
    first_frame_accuracy: dict[str, float]
    per_task_recall: dict[str, dict[str, float]]  # classifier -> task -> share of its test frames named right
    confusions: list[tuple[str, str, float]]  # (true, predicted, share of the true task's frames), k-NN
    first_frame_confusions: list[tuple[str, str, float]]  # the same over first frames only
    seconds: float


def expert_frames(task: str, seeds: range) -> tuple[np.ndarray, np.ndarray]:
    """(frames, 39) observations of the expert's episodes, and (frames,) bool: first frame of an episode."""
    from lerobot_meat.envs.metaworld_state import MetaworldStateEnv, expert_policy

    env = MetaworldStateEnv(task)
    policy = expert_policy(env.env_name)
    frames, first = [], []
    try:
        for seed in seeds:
            observation, _ = env.reset(seed=seed)
            for step in range(env.unwrapped.metaworld_env.max_path_length):
                frames.append(np.concatenate([observation["agent_pos"], observation["environment_state"]]))
                first.append(step == 0)
                observation, _, terminated, truncated, _ = env.step(
                    policy.get_action(env.metaworld_observation)
                )
                if terminated or truncated:
                    break
    finally:
        env.close()
    return np.asarray(frames), np.asarray(first)


def measure(config: TaskIdentityConfig) -> TaskIdentity:
    from sklearn.linear_model import LogisticRegression
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    start = time.perf_counter()
    fit, test = [], []
    for label, task in enumerate(tqdm(config.tasks, desc="expert episodes", unit="task")):
        x, _ = expert_frames(task, range(config.seed, config.seed + config.episodes))
        fit.append((x, np.full(len(x), label)))
        test_seed = config.seed + 100000
        x, first = expert_frames(task, range(test_seed, test_seed + config.test_episodes))
        test.append((x, np.full(len(x), label), first))
    x_fit, y_fit = np.concatenate([x for x, _ in fit]), np.concatenate([y for _, y in fit])
    x_test = np.concatenate([x for x, _, _ in test])
    y_test = np.concatenate([y for _, y, _ in test])
    first = np.concatenate([f for _, _, f in test])
    classifiers = {
        "logistic regression": make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000)),
        "1-nearest neighbour": make_pipeline(StandardScaler(), KNeighborsClassifier(n_neighbors=1)),
    }
    accuracy, first_accuracy, recall, predictions = {}, {}, {}, {}
    for name, classifier in classifiers.items():
        predicted = classifier.fit(x_fit, y_fit).predict(x_test)
        predictions[name] = predicted
        accuracy[name] = float((predicted == y_test).mean())
        first_accuracy[name] = float((predicted[first] == y_test[first]).mean())
        recall[name] = {
            task: float((predicted[y_test == i] == i).mean()) for i, task in enumerate(config.tasks)
        }
    knn = predictions["1-nearest neighbour"]

    def confusions(among: np.ndarray) -> list[tuple[str, str, float]]:
        found = []
        for i, true in enumerate(config.tasks):
            for j, other in enumerate(config.tasks):
                share = float((knn[among & (y_test == i)] == j).mean())
                if i != j and share >= 0.01:
                    found.append((true, other, share))
        return sorted(found, key=lambda c: -c[2])

    return TaskIdentity(list(config.tasks), len(x_fit), len(x_test), accuracy, first_accuracy, recall,
                        confusions(np.ones_like(first)), confusions(first),
                        time.perf_counter() - start)  # fmt: skip


def to_markdown(result: TaskIdentity) -> str:
    names = list(result.accuracy)

    def pct(value: float) -> str:
        return format_value(value, "pct")

    overall = markdown_table(
        ["classifier", f"all test frames ({result.frames_test})", "first frames"],
        [[n, pct(result.accuracy[n]), pct(result.first_frame_accuracy[n])] for n in names],
    )
    by_task = markdown_table(
        ["task", *names],
        [[task, *(pct(result.per_task_recall[n][task]) for n in names)] for task in result.tasks],
    )
    every = {(true, other): share for true, other, share in result.confusions}
    first = {(true, other): share for true, other, share in result.first_frame_confusions}
    pairs = sorted(
        every.keys() | first.keys(), key=lambda pair: (-every.get(pair, 0.0), -first.get(pair, 0.0))
    )
    confused = markdown_table(
        ["true task", "taken for (1-nearest neighbour)", "share of its frames", "of its first frames"],
        [[true, other, pct(every.get((true, other), 0.0)), pct(first.get((true, other), 0.0))]
         for true, other in pairs],
    )  # fmt: skip
    return f"{overall}\n{by_task}\n{confused}"


def run(config: TaskIdentityConfig) -> None:
    if config.output_dir is not None and Path(config.output_dir).is_file():
        raise CommandError(f"--output_dir={config.output_dir} is a file")
    result = measure(config)
    text = to_markdown(result)
    print(text)
    if config.output_dir is not None:
        out = Path(config.output_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "task_identity.json", {"config": asdict(config), "result": asdict(result)})
        (out / "task_identity.md").write_text(text)


COMMAND = Command(
    prog="metaworld_task_identity.py",
    config_class=TaskIdentityConfig,
    run=run,
    description="How well one frame of the mw_state observation names its MetaWorld task.",
    exit_status="exit status: 0 when measured, 2 for a bad flag (one line), 130 on Ctrl-C",
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
