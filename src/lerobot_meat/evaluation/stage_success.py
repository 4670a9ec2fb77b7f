"""Stage-wise success (the paper's Table 1) from `lerobot-eval`'s `eval_info.json`.

A task's rewards are stages (`TaskSpec.stage_names`; ALOHA Transfer Cube: 1 touch, 2 lift, 3 attempted
transfer, 4 transfer; Franka Kitchen: the number of subtasks completed, so its columns p1..p4 are the shares
of episodes completing at least k subtasks). The rate of stage k is the share of episodes whose maximum
reward reached k. Several runs (seeds) are aggregated as mean and sample standard deviation over runs, per
column of the task's `table_columns`. Kitchen's per-subtask rates come from the env's subtask log
(`subtask_rates`).
"""

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_meat.reporting import markdown_table
from lerobot_meat.tasks import get_task


@dataclass
class StageColumn:
    """One column of a stage table: the success rate (%) of reaching `stage`, over runs."""

    stage: int
    mean: float
    std: float  # sample std over runs; 0 with one run
    per_run: list[float]


@dataclass
class StageTable:
    """Stage-wise success of one model on one task, aggregated over runs (seeds)."""

    task: str
    n_runs: int
    n_episodes: list[int]
    columns: dict[str, StageColumn]

    def to_dict(self) -> dict:
        return asdict(self)


def stage_rates(max_rewards, max_stage: int) -> dict[int, float]:
    """{k: share of episodes whose max reward >= k} for k = 1..max_stage, from per-episode max rewards."""
    rewards = np.asarray(max_rewards, dtype=float)
    if rewards.size == 0:
        raise ValueError("no episodes: max_rewards is empty")
    return {k: float((rewards >= k).mean()) for k in range(1, max_stage + 1)}


def max_rewards_from_eval_info(path: Path) -> list[float]:
    """Per-episode max rewards of every task in one `eval_info.json`."""
    try:
        info = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(
            f"{path} is not valid JSON ({error}); is it lerobot-eval's eval_info.json?"
        ) from None
    if not isinstance(info, dict) or "per_task" not in info:
        raise ValueError(f"{path} has no 'per_task' entry; is it lerobot-eval's eval_info.json?")
    return [reward for task in info["per_task"] for reward in task["metrics"]["max_rewards"]]


def aggregate_runs(runs: list[list[float]], task: str) -> StageTable:
    """The task's table columns per run (rates in percent), then mean / std over runs."""
    spec = get_task(task)
    per_run = [stage_rates(rewards, spec.max_stage) for rewards in runs]
    columns = {}
    for name, stage in spec.table_columns.items():
        values = np.array([rates[stage] for rates in per_run]) * 100
        columns[name] = StageColumn(
            stage=stage,
            mean=float(values.mean()),
            std=float(values.std(ddof=1)) if len(values) > 1 else 0.0,
            per_run=values.tolist(),
        )
    return StageTable(task=task, n_runs=len(runs), n_episodes=[len(r) for r in runs], columns=columns)


def to_markdown(table: StageTable, label: str = "model") -> str:
    cells = [
        f"{column.mean:.1f} ± {column.std:.1f}" if table.n_runs > 1 else f"{column.mean:.1f}"
        for column in table.columns.values()
    ]
    episodes = "+".join(str(n) for n in table.n_episodes)
    return (
        markdown_table(["model", *table.columns], [[label, *cells]])
        + f"\nSuccess rate (%) per stage; {table.n_runs} run(s), {episodes} episodes; mean ± std over runs.\n"
    )


@dataclass
class SubtaskRates:
    """Per-subtask completion rates of episodes logged by the `franka_kitchen` env (`env.subtask_log`)."""

    tasks: list[str]
    n_episodes: int
    rates: dict[str, float]  # subtask -> share of episodes that completed it (percent)

    def to_markdown(self) -> str:
        table = markdown_table(self.tasks, [[f"{self.rates[task]:.1f}" for task in self.tasks]])
        return f"{table}\nCompletion rate (%) per subtask over {self.n_episodes} episodes.\n"


def subtask_rates(path: Path) -> SubtaskRates:
    """Per-subtask completion rates from a subtask log (one JSON line per episode: `tasks`, `completed`)."""
    records = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as error:
                raise ValueError(f"{path} line {number} is not a JSON record ({error})") from error
    if not records:
        raise ValueError(f"{path} holds no episodes; was it written by --env.subtask_log?")
    tasks = records[0].get("tasks") if isinstance(records[0], dict) else None
    if not isinstance(tasks, list):
        raise ValueError(f"{path} line 1 has no 'tasks' list; was it written by --env.subtask_log?")
    for number, record in enumerate(records, 1):
        if record.get("tasks") != tasks or len(record.get("completed", [])) != len(tasks):
            raise ValueError(f"{path} line {number}: its tasks differ from the first line's {tasks}")
    flags = np.array([record["completed"] for record in records], dtype=bool)
    return SubtaskRates(
        tasks=list(tasks),
        n_episodes=len(records),
        rates={task: float(flags[:, i].mean() * 100) for i, task in enumerate(tasks)},
    )
