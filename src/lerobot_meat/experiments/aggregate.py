"""The experiment's tables as typed records, from finished runs only.

- Table 1 per task and model: stage-wise success, mean ± std over seeds (`evaluation.stage_success`).
- Table 3 per task and MEAT model: the routing figures of the dataset replay, mean ± std over seeds.
- For every (model, reference) comparison: the difference in final-stage success with a percentile
  bootstrap interval (`bootstrap_difference`).
- Table 2 per task and model, where the plan asks for it (`success_summary`): "highest | average" success
  over seeds or over evaluated checkpoints (`table2_row`).

`aggregate_results` is a pure function of per-episode rewards and routing rows; `collect` reads those from a
plan's run directories, and `aggregate_plan` does both. `to_dict()` gives the `results.json` layout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.evaluation.chunk_error_report import ChunkErrorTable, chunk_error_table
from lerobot_meat.evaluation.chunk_error_report import to_dict as chunk_error_dict
from lerobot_meat.evaluation.stage_success import StageTable, aggregate_runs, max_rewards_from_eval_info
from lerobot_meat.experiments.plan import Plan
from lerobot_meat.experiments.stages import read_routing_row
from lerobot_meat.experiments.store import (
    DatasetStatus,
    RunStatus,
    RunStore,
    read_dataset_status,
    read_run_status,
)
from lerobot_meat.tasks import TASKS

BOOTSTRAP_SAMPLES = 10_000
BOOTSTRAP_SEED = 0

# task -> model -> seed -> per-episode max rewards
Rewards = Mapping[str, Mapping[str, Mapping[int, Sequence[float]]]]
# task -> model -> seed -> training step -> per-episode max rewards of an intermediate checkpoint
CheckpointRewards = Mapping[str, Mapping[str, Mapping[int, Mapping[int, Sequence[float]]]]]
# task -> model -> seed -> Table 3 row (`routing/table3.json`'s first row)
RoutingRows = Mapping[str, Mapping[str, Mapping[int, Mapping[str, Any]]]]


@dataclass
class BootstrapInterval:
    """A difference in stage success (percentage points, A - B) and its percentile bootstrap interval."""

    stage: int
    difference_pp: float
    ci_low_pp: float
    ci_high_pp: float
    level: float
    n_boot: int
    rng_seed: int
    n_seeds: list[int]  # [A, B]
    n_episodes: list[int]  # [A, B], over all seeds


@dataclass
class Difference:
    model: str
    reference: str
    interval: BootstrapInterval

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "reference": self.reference, **asdict(self.interval)}


@dataclass
class StageRow:
    """Table 1's row of one model: its seeds and their stage table."""

    seeds: list[int]
    table: StageTable

    def to_dict(self) -> dict[str, Any]:
        return {"seeds": self.seeds, **self.table.to_dict()}


@dataclass
class Figure:
    """One Table 3 figure over seeds; None where no seed has a finite value."""

    mean: float | None
    std: float | None  # sample std; 0 with one seed
    per_seed: list[float | None]


@dataclass
class RoutingRow:
    """Table 3's row of one model: its seeds and every figure (keyed as in `routing.report`)."""

    seeds: list[int]
    figures: dict[str, Figure]


@dataclass
class Table2Row:
    """Table 2's "highest | average" final-stage success (%) of one model; `table2_row` says how.

    Attributes:
        over: "seeds" or "checkpoints".
        per_seed: Each seed's success (%) at each evaluated checkpoint, in training order, the final last.
    """

    over: str
    highest: float
    average: float
    seeds: list[int]
    steps: list[int]
    per_seed: list[list[float]]


def table2_row(rates: Mapping[int, Sequence[float]], over: str, steps: Sequence[int]) -> Table2Row:
    """Table 2's cell from each seed's success rates (%) at its evaluated checkpoints (the final last).

    over="seeds": highest = the best seed's final-checkpoint success, average = the mean over seeds of the
    final-checkpoint success (intermediate checkpoints are not used).
    over="checkpoints": per seed, its best and its mean success over the evaluated checkpoints; highest =
    the mean over seeds of each seed's best, average = the mean over seeds of each seed's mean (RoboMimic's
    way of reporting: checkpoint selection by evaluation success, averaged over seeds).
    """
    seeds = sorted(rates)
    per_seed = [[float(rate) for rate in rates[seed]] for seed in seeds]
    if not per_seed or any(not values for values in per_seed):
        raise ValueError("every seed needs at least one evaluated checkpoint")
    if over == "seeds":
        finals = [values[-1] for values in per_seed]
        highest, average = max(finals), float(np.mean(finals))
    elif over == "checkpoints":
        highest = float(np.mean([max(values) for values in per_seed]))
        average = float(np.mean([np.mean(values) for values in per_seed]))
    else:
        raise ValueError(f"over must be 'seeds' or 'checkpoints', got {over!r}")
    return Table2Row(over, float(highest), average, seeds, list(steps), per_seed)


@dataclass
class TaskResults:
    table1: dict[str, StageRow] = field(default_factory=dict)
    table3: dict[str, RoutingRow] = field(default_factory=dict)
    differences: list[Difference] = field(default_factory=list)
    table2: dict[str, Table2Row] = field(default_factory=dict)
    chunk_error: ChunkErrorTable | None = None  # with the plan's `chunk_error` stage
    # done runs without a chunk-error file (finished before the plan enabled the stage): not in the table
    chunk_error_missing: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "table1": {model: row.to_dict() for model, row in self.table1.items()},
            "table3": {model: asdict(row) for model, row in self.table3.items()},
            "differences": [difference.to_dict() for difference in self.differences],
        }
        if self.table2:
            data["table2"] = {model: asdict(row) for model, row in self.table2.items()}
        if self.chunk_error is not None:
            data["chunk_error"] = chunk_error_dict(self.chunk_error)
        if self.chunk_error_missing:
            data["chunk_error_missing"] = list(self.chunk_error_missing)
        return data


@dataclass
class Results:
    tasks: dict[str, TaskResults]
    failed: list[RunStatus] = field(default_factory=list)  # excluded from every table
    pending: list[str] = field(default_factory=list)  # ids of runs not executed yet
    plan: str = ""
    datasets: dict[str, DatasetStatus] = field(default_factory=dict)
    # a results key that is not a registry task (a task group, its tasks' episodes pooled, or a group's
    # member, `<group>/<member>`) -> the registry task whose stages it is counted by
    stage_tasks: dict[str, str] = field(default_factory=dict)
    pooled: list[str] = field(default_factory=list)  # the keys of task groups

    def stage_task(self, key: str) -> str:
        return self.stage_tasks.get(key, key)

    def to_dict(self) -> dict[str, Any]:
        return {
            "tasks": {task: results.to_dict() for task, results in self.tasks.items()},
            "failed": [status.to_dict() for status in self.failed],
            "pending": list(self.pending),
            "plan": self.plan,
            "datasets": {task: status.to_dict() for task, status in self.datasets.items()},
        }


def bootstrap_difference(
    runs_a: Sequence[Sequence[float]],
    runs_b: Sequence[Sequence[float]],
    stage: int,
    n_boot: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = 0.95,
) -> BootstrapInterval:
    """Difference in stage-`stage` success (percentage points, A - B) with a percentile bootstrap interval.

    The estimate is the difference of the Table 1 means (mean over seeds of each seed's success rate).
    Each bootstrap replicate resamples, for each model independently, its seeds with replacement and then
    the episodes within every drawn seed with replacement. Episodes are 0/1, so drawing n of them with
    replacement from a seed with rate p is exactly Binomial(n, p) / n, which is what is drawn (fast, and
    the same distribution). With few seeds the seed level has little to resample: the interval is then
    mostly episode noise and understates training-seed spread, which the ± std in Table 1 shows instead.
    """
    rng = np.random.default_rng(seed)

    def replicate(runs: Sequence[Sequence[float]]) -> tuple[float, np.ndarray]:
        if not runs or any(len(r) == 0 for r in runs):
            raise ValueError("every run needs at least one episode")
        n = np.array([len(r) for r in runs])
        p = np.array([float((np.asarray(r, dtype=float) >= stage).mean()) for r in runs])
        picks = rng.integers(0, len(runs), size=(n_boot, len(runs)))
        rates = rng.binomial(n[picks], p[picks]) / n[picks]
        return float(p.mean()), rates.mean(axis=1)

    mean_a, boot_a = replicate(runs_a)
    mean_b, boot_b = replicate(runs_b)
    diffs = (boot_a - boot_b) * 100
    alpha = (1 - level) / 2
    low, high = np.quantile(diffs, [alpha, 1 - alpha])
    return BootstrapInterval(
        stage=stage,
        difference_pp=(mean_a - mean_b) * 100,
        ci_low_pp=float(low),
        ci_high_pp=float(high),
        level=level,
        n_boot=n_boot,
        rng_seed=seed,
        n_seeds=[len(runs_a), len(runs_b)],
        n_episodes=[sum(len(r) for r in runs_a), sum(len(r) for r in runs_b)],
    )


def _figure(values: Sequence[Any]) -> Figure:
    array = np.array([np.nan if v is None else float(v) for v in values])
    finite = array[np.isfinite(array)]
    return Figure(
        mean=float(finite.mean()) if finite.size else None,
        std=float(finite.std(ddof=1)) if finite.size > 1 else (0.0 if finite.size else None),
        per_seed=[None if not np.isfinite(v) else float(v) for v in array],
    )


def aggregate_results(
    max_rewards: Rewards,
    routing: RoutingRows,
    comparisons: Sequence[tuple[str, str]],
    failed: Sequence[RunStatus] = (),
    pending: Sequence[str] = (),
    n_boot: int = BOOTSTRAP_SAMPLES,
    success_summary: str | None = None,
    checkpoint_rewards: CheckpointRewards | None = None,
    final_step: int = 0,
    stage_tasks: Mapping[str, str] | None = None,
    pooled: Sequence[str] = (),
) -> Results:
    """The tables from finished runs; a comparison is reported per task when both models have runs.

    With `success_summary`, Table 2 from each seed's final rewards (at training step `final_step`) and, for
    "checkpoints", its intermediate checkpoints' `checkpoint_rewards`. `stage_tasks` maps a key of
    `max_rewards` that is not a registry task (a task group or a group's member) to the task whose stages
    count its rewards; `pooled` names the keys of task groups (their members' episodes pooled).
    """
    stage_tasks = dict(stage_tasks or {})
    # routing draws with matplotlib; imported here so that reading a plan does not load it.
    from lerobot_meat.routing.tables import TABLE3_COLUMNS

    tasks: dict[str, TaskResults] = {}
    for task, models in max_rewards.items():
        results = TaskResults()
        spec = TASKS[stage_tasks.get(task, task)]
        for model, seeds in models.items():
            if seeds:
                ordered = sorted(seeds)
                results.table1[model] = StageRow(
                    ordered, aggregate_runs([list(seeds[s]) for s in ordered], spec.name)
                )
        for model, rows in routing.get(task, {}).items():
            if rows:
                figures = {
                    key: _figure([row.get(key) for row in rows.values()]) for _, key, _ in TABLE3_COLUMNS
                }
                results.table3[model] = RoutingRow(sorted(rows), figures)
        for model, reference in comparisons:
            if model in results.table1 and reference in results.table1:
                runs_a = [list(models[model][s]) for s in sorted(models[model])]
                runs_b = [list(models[reference][s]) for s in sorted(models[reference])]
                interval = bootstrap_difference(runs_a, runs_b, spec.max_stage, n_boot=n_boot)
                results.differences.append(Difference(model, reference, interval))
        if success_summary is not None:
            stage = spec.max_stage
            for model in results.table1:
                seeds = models[model]
                earlier = (checkpoint_rewards or {}).get(task, {}).get(model, {})
                steps = sorted({step for seed in seeds for step in earlier.get(seed, {})})
                if success_summary == "seeds":
                    steps = []  # the final checkpoints only
                rates = {
                    seed: [_success(earlier[seed][step], stage) for step in steps]
                    + [_success(seeds[seed], stage)]
                    for seed in seeds
                }
                results.table2[model] = table2_row(rates, success_summary, [*steps, final_step])
        tasks[task] = results
    return Results(tasks, list(failed), list(pending), stage_tasks=stage_tasks, pooled=list(pooled))


def _success(max_rewards: Sequence[float], stage: int) -> float:
    """Final-stage success (%) of one evaluation."""
    return 100.0 * float((np.asarray(max_rewards, dtype=float) >= stage).mean())


@dataclass
class Collected:
    """What a plan's run directories hold: `aggregate_results`' inputs."""

    max_rewards: dict[str, dict[str, dict[int, list[float]]]]
    routing: dict[str, dict[str, dict[int, dict[str, Any]]]]
    failed: list[RunStatus]
    pending: list[str]
    # task -> model -> seed -> step -> rewards of the intermediate checkpoints the plan evaluates
    checkpoints: dict[str, dict[str, dict[int, dict[int, list[float]]]]] = field(default_factory=dict)


def collect(plan: Plan, store: RunStore) -> Collected:
    """Read every run's results; only runs whose status is done count."""
    # A group's tasks, then the group itself: its tasks' episodes pooled (their mean success).
    data = Collected({key: {model: {} for model in plan.models} for key in plan.result_keys()}, {}, [], [])
    for run in plan.runs():
        status = read_run_status(store, run)
        if status is None:
            data.pending.append(run.id)
            continue
        if not status.done:
            data.failed.append(status)
            continue
        directory = store.run_dir(run)
        members = plan.members(run.task)
        try:
            if members == [run.task]:
                data.max_rewards[run.task][run.model][run.seed] = max_rewards_from_eval_info(
                    directory / "eval_info.json"
                )
            else:
                pooled = []
                for member in members:
                    rewards = max_rewards_from_eval_info(directory / f"eval.{member}_info.json")
                    data.max_rewards[plan.member_key(run.task, member)][run.model][run.seed] = rewards
                    pooled += rewards
                data.max_rewards[run.task][run.model][run.seed] = pooled
            for step in plan.eval_steps()[:-1]:
                rewards = max_rewards_from_eval_info(directory / f"eval_{step}_info.json")
                data.checkpoints.setdefault(run.task, {}).setdefault(run.model, {}).setdefault(run.seed, {})
                data.checkpoints[run.task][run.model][run.seed][step] = rewards
            if plan.records_routing(run):
                row = read_routing_row(directory / "routing" / "table3.json")
                data.routing.setdefault(run.task, {}).setdefault(run.model, {})[run.seed] = row
        except (OSError, ValueError, KeyError, IndexError) as error:
            # A "done" run with unreadable files is reported, not silently dropped or allowed to crash.
            for key in {*(plan.member_key(run.task, member) for member in members), run.task}:
                data.max_rewards[key][run.model].pop(run.seed, None)
            data.failed.append(
                replace(status, failed_stage="aggregate", error=f"unreadable results: {error}")
            )
    return data


def collect_chunk_errors(
    plan: Plan, store: RunStore, missing: list[str] | None = None
) -> dict[str, dict[str, list[ChunkErrors]]]:
    """task -> model -> the chunk errors of its done runs, in seed order (empty without the stage). The ids
    of done runs without a chunk-error file (finished before the stage was enabled) go to `missing`."""
    found: dict[str, dict[str, list[ChunkErrors]]] = {}
    if not plan.chunk_error.enabled:
        return found
    for run in plan.runs():
        status = read_run_status(store, run)
        path = store.run_dir(run) / "chunk_error.json"
        if status is None or not status.done:
            continue
        if path.is_file():
            found.setdefault(run.task, {}).setdefault(run.model, []).append(ChunkErrors.load(path))
        elif missing is not None:
            missing.append(run.id)
    return found


def aggregate_plan(
    plan: Plan, output_dir: Path | str | None = None, n_boot: int = BOOTSTRAP_SAMPLES
) -> Results:
    """The plan's results from whatever exists under its output directory (nothing is written)."""
    store = RunStore(Path(output_dir or plan.output_dir))
    data = collect(plan, store)
    results = aggregate_results(
        data.max_rewards,
        data.routing,
        plan.comparison_pairs(),
        data.failed,
        data.pending,
        n_boot,
        success_summary=plan.success_summary,
        checkpoint_rewards=data.checkpoints,
        final_step=plan.train.steps,
        stage_tasks={key: plan.task_spec(key).name for key in plan.result_keys() if key not in TASKS},
        pooled=[task for task in plan.tasks if task in plan.task_groups],
    )
    results.plan = plan.name
    missing: list[str] = []
    for task, models in collect_chunk_errors(plan, store, missing).items():
        if task in results.tasks:
            results.tasks[task].chunk_error = chunk_error_table(models, plan.comparison_pairs(), n_boot)
    for run_id in missing:
        task = run_id.split("/", 1)[0]
        if task in results.tasks:
            results.tasks[task].chunk_error_missing.append(run_id)
    for task in plan.tasks:
        status = read_dataset_status(store, task)
        if status is not None:
            results.datasets[task] = status
    return results
