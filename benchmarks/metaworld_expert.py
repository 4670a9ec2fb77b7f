"""MetaWorld's scripted experts in the mw_state env: success per task on seeds no recording uses, episode
lengths, and what a step costs with and without LeRobot's 480x480 camera image.

    MUJOCO_GL=egl .venv/bin/python benchmarks/metaworld_expert.py --episodes=50 --seed=300000 \\
        --output_dir=docs/benchmark_runs/metaworld_expert
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_meat.command_line import Command
from lerobot_meat.reporting import format_value, markdown_table, write_json
from lerobot_meat.tasks import METAWORLD_TASKS, get_task, metaworld_task_name


@dataclass
class ExpertConfig:
    tasks: list[str] = field(default_factory=lambda: [metaworld_task_name(name) for name in METAWORLD_TASKS])
    episodes: int = 50  # expert episodes per task
    seed: int = 300000  # episode i uses seed + i: seeds no plan records or evaluates on
    render_frames: int = 20  # 480x480 corner2 frames timed on the first task, by each renderer (0: none)
    output_dir: Path | None = None  # metaworld_expert.json and .md go here

    def __post_init__(self) -> None:
        known = [metaworld_task_name(name) for name in METAWORLD_TASKS]
        unknown = [task for task in self.tasks if task not in known]
        if unknown or not self.tasks:
            raise ValueError(f"--tasks must be from {known}, unknown: {unknown}")
        if self.episodes < 1 or self.render_frames < 0:
            raise ValueError("--episodes must be >= 1 and --render_frames >= 0")


@dataclass
class ExpertRow:
    task: str
    successes: int
    episodes: int
    median_steps: float | None  # of the successful episodes
    ms_per_step: float  # physics and the expert, no rendering


def expert_row(task: str, episodes: int, seed: int) -> ExpertRow:
    from lerobot_meat.datasets.scripted.metaworld_recorder import run_expert
    from lerobot_meat.envs.metaworld_state import MetaworldStateEnv

    env = MetaworldStateEnv(task)
    lengths, steps, start = [], 0, time.perf_counter()
    try:
        for i in range(episodes):
            episode = run_expert(env, seed + i, get_task(task).episode_length)
            steps += len(episode.frames)
            if episode.success:
                lengths.append(episode.success_step + 1)
    finally:
        env.close()
    median = float(np.median(lengths)) if lengths else None
    return ExpertRow(task, len(lengths), episodes, median, 1000 * (time.perf_counter() - start) / steps)


def _ms_per_frame(render, frames: int) -> float:
    render()  # the first frame builds the GL context
    start = time.perf_counter()
    for _ in range(frames):
        render()
    return 1000 * (time.perf_counter() - start) / frames


def render_ms(task: str, frames: int) -> dict[str, float]:
    """Milliseconds per 480x480 corner2 frame (LeRobot's metaworld observation image): through MetaWorld's own
    renderer, as LeRobot's env renders it, and through the lab's (`envs/rendering.py`), as mw_state does."""
    import metaworld

    from lerobot_meat.envs.metaworld_state import BENCHMARK_SEED, MetaworldStateEnv

    env_name = get_task(task).gym_id.removeprefix("metaworld-")
    benchmark = metaworld.MT1(env_name, seed=BENCHMARK_SEED)
    theirs = benchmark.train_classes[env_name](render_mode="rgb_array", camera_name="corner2")
    theirs.set_task(benchmark.train_tasks[0])
    ours = MetaworldStateEnv(task, visualization_height=480, visualization_width=480)
    try:
        theirs.reset(seed=0)
        ours.reset(seed=0)
        return {"metaworld": _ms_per_frame(theirs.render, frames), "lab": _ms_per_frame(ours.render, frames)}
    finally:
        theirs.close()
        ours.close()


def run(config: ExpertConfig) -> None:
    rows = [expert_row(task, config.episodes, config.seed) for task in tqdm(config.tasks, unit="task")]
    render = render_ms(config.tasks[0], config.render_frames) if config.render_frames else None
    table = markdown_table(
        ["task", "expert success", "median steps to success", "ms per step (no rendering)"],
        [
            [
                row.task,
                f"{row.successes}/{row.episodes} ({format_value(row.successes / row.episodes, 'pct')})",
                format_value(row.median_steps, "{:.0f}"),
                f"{row.ms_per_step:.2f}",
            ]
            for row in rows
        ],
    )
    if render is not None:
        table += (
            f"\nOne 480x480 corner2 frame ({config.tasks[0]}): {render['metaworld']:.1f} ms through "
            f"MetaWorld's renderer (as LeRobot's metaworld env renders), {render['lab']:.1f} ms through the "
            "lab's.\n"
        )
    print(table)
    if config.output_dir is not None:
        out = Path(config.output_dir)
        out.mkdir(parents=True, exist_ok=True)
        record = {"config": asdict(config), "rows": [asdict(row) for row in rows], "render_ms": render}
        write_json(out / "metaworld_expert.json", record)
        (out / "metaworld_expert.md").write_text(table)


COMMAND = Command(
    prog="metaworld_expert.py",
    config_class=ExpertConfig,
    run=run,
    description="MetaWorld's experts in mw_state: success per task, episode lengths, step and render costs.",
    exit_status="exit status: 0 when measured, 2 for a bad flag (one line), 130 on Ctrl-C",
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
