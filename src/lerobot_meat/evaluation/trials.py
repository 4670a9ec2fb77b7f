"""Real-robot trial bookkeeping: the operator marks, per trial, the stage reached and the efforts it took.

One JSON line per trial in a log file (appended as trials run, so a crash loses nothing already marked):

    {"task": "lite6_chopsticks", "model": "MEAT", "seed": 0, "stage": 4, "efforts": [2, 1]}

`stage` is the last stage reached in order (the task's `stage_names` in `lerobot_meat.tasks`: 0 nothing,
max_stage success); `efforts` counts the attempts per object (chopstick 1, chopstick 2, ...) up to
`MAX_EFFORTS`, the paper's retry budget (Fig. 12), after which the object is a FAIL. Aggregation reuses the
simulated tasks' stage-success code (`stage_success.aggregate_runs`): one run = one (model, seed).
"""

import json
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_meat.evaluation.stage_success import StageTable, aggregate_runs
from lerobot_meat.reporting import markdown_table
from lerobot_meat.tasks import get_task

MAX_EFFORTS = 4
# The paper's real-robot tables: table -> the tasks whose columns it shows, in order.
TABLES = {
    "table4": ("lite6_chopsticks",),
    "table5": ("lite6_plug_insertion", "lite6_stack4", "lite6_sort_pens", "lite6_sort_chopsticks"),
}


@dataclass(frozen=True)
class Trial:
    """One real trial as the operator marked it."""

    task: str
    model: str
    stage: int
    seed: int = 0
    efforts: list[int] = field(default_factory=list)

    def __post_init__(self):
        spec = get_task(self.task)
        if spec.env_type != "lite6_real":
            raise ValueError(f"task {self.task!r} is simulated; real trials are of the lite6_* tasks")
        if not 0 <= self.stage <= spec.max_stage:
            raise ValueError(
                f"stage must be 0..{spec.max_stage} for {self.task} ({', '.join(spec.stage_names)}), "
                f"got {self.stage}"
            )
        if any(not 1 <= e <= MAX_EFFORTS + 1 for e in self.efforts):
            raise ValueError(
                f"efforts must each be 1..{MAX_EFFORTS + 1} (over {MAX_EFFORTS}: FAIL), got {self.efforts}"
            )


def append_trial(log: Path, trial: Trial) -> None:
    """Append one trial to the log (creating it)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as file:
        file.write(json.dumps(asdict(trial)) + "\n")


def read_trials(log: Path) -> list[Trial]:
    """Every trial of a log; a malformed line is an error naming the file and line."""
    trials = []
    for number, line in enumerate(Path(log).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            trials.append(Trial(**json.loads(line)))
        except (json.JSONDecodeError, TypeError, ValueError) as error:
            raise ValueError(f"{log}:{number}: not a trial ({error}): {line!r}") from error
    return trials


def stage_tables(trials: list[Trial]) -> dict[tuple[str, str], StageTable]:
    """(model, task) -> its stage table, runs = seeds."""
    runs: dict[tuple[str, str], dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for trial in trials:
        runs[(trial.model, trial.task)][trial.seed].append(float(trial.stage))
    return {
        key: aggregate_runs([by_seed[seed] for seed in sorted(by_seed)], key[1])
        for key, by_seed in runs.items()
    }


@dataclass(frozen=True)
class Efforts:
    """Fig. 12 for one model and object: mean efforts over the trials that attempted it, and the FAILs."""

    mean: float
    attempted: int
    failed: int


def efforts(trials: list[Trial], task: str) -> dict[str, list[Efforts]]:
    """model -> per object (in order) the efforts figures of `task`'s trials."""
    per_model: dict[str, list[list[int]]] = defaultdict(list)
    for trial in trials:
        if trial.task == task:
            for index, count in enumerate(trial.efforts):
                objects = per_model[trial.model]
                while len(objects) <= index:
                    objects.append([])
                objects[index].append(count)
    return {
        model: [
            Efforts(
                mean=float(np.mean(np.minimum(counts, MAX_EFFORTS))),
                attempted=len(counts),
                failed=int(sum(c > MAX_EFFORTS for c in counts)),
            )
            for counts in objects
        ]
        for model, objects in per_model.items()
    }


def table_markdown(trials: list[Trial], table: str) -> str:
    """The paper's Table 4 or 5: a row per model, the table's tasks' columns, success rates (%)."""
    if table not in TABLES:
        raise ValueError(f"table must be one of {sorted(TABLES)}, got {table!r}")
    tables = stage_tables(trials)
    tasks = TABLES[table]
    models = sorted({model for model, task in tables if task in tasks})
    if not models:
        raise ValueError(f"no trials of {list(tasks)} in the log")
    header = ["model"] + [
        f"{get_task(t).name.removeprefix('lite6_')}: {c}" for t in tasks for c in get_task(t).table_columns
    ]
    rows = []
    for model in models:
        cells = [model]
        for task in tasks:
            task_table = tables.get((model, task))
            for name in get_task(task).table_columns:
                if task_table is None:
                    cells.append("-")
                else:
                    column = task_table.columns[name]
                    cells.append(
                        f"{column.mean:.0f} ± {column.std:.0f}"
                        if task_table.n_runs > 1
                        else f"{column.mean:.0f}"
                    )
        rows.append(cells)
    counts = ", ".join(
        f"{model} {task.removeprefix('lite6_')} {sum(table.n_episodes)}"
        for (model, task), table in sorted(tables.items())
        if task in tasks
    )
    return (
        markdown_table(header, rows)
        + f"\nSuccess rate (%) per stage; trials: {counts}; mean ± std over seeds where there are several.\n"
    )


def efforts_markdown(trials: list[Trial], task: str = "lite6_chopsticks") -> str:
    """Fig. 12's numbers: average efforts per object until success or FAIL (over `MAX_EFFORTS`)."""
    figures = efforts(trials, task)
    if not figures:
        raise ValueError(f"no trials of {task} with efforts in the log")
    n_objects = max(len(objects) for objects in figures.values())
    header = ["model"] + [f"object {i + 1}: mean efforts (attempted, FAIL)" for i in range(n_objects)]
    rows = []
    for model, objects in sorted(figures.items()):
        cells = [f"{e.mean:.2f} ({e.attempted}, {e.failed})" for e in objects]
        rows.append([model, *cells, *["-"] * (n_objects - len(cells))])
    note = f"\nEfforts are capped at {MAX_EFFORTS}; over that an object is a FAIL.\n"
    return markdown_table(header, rows) + note
