"""Execute a plan: pick the runs that still need work and hand them to an executor as jobs.

A run whose `status.json` says done is left as it is, and so is a failed one when failed runs are not to
be retried; inside a retried run every stage whose output is complete is skipped (`stages`). A plan can
therefore be finished across several invocations, with `--only` picking runs by id.
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path

from lerobot_meat.experiments.commands import run_commands
from lerobot_meat.experiments.executors import Executor, Job, LocalExecutor
from lerobot_meat.experiments.plan import Plan, Run, select_runs
from lerobot_meat.experiments.stages import dataset_stages
from lerobot_meat.experiments.store import RunStatus, RunStore, read_run_status, write_json


def dry_run(plan: Plan, store: RunStore, runs: Sequence[Run], log: Callable[[str], None] = print) -> None:
    """Log every command the runs would execute (datasets first), writing nothing."""
    for task in dict.fromkeys(run.task for run in runs):
        for stage in dataset_stages(plan, store, task):
            log(f"# dataset {task} {stage.name}\n{shlex.join(stage.command)}")
    for run in runs:
        for stage, cmd in run_commands(plan, store, run).items():
            log(f"# {run.id} {stage}\n{shlex.join(cmd)}")


def execute_plan(
    plan: Plan,
    output_dir: Path | str | None = None,
    only: Sequence[str] | None = None,
    retry_failed: bool = True,
    executor: Executor | None = None,
) -> dict[str, RunStatus]:
    """Execute the plan's runs (those matching `only`), skipping finished ones; returns {run id: status}
    in plan order. Runs left as they were come back with `skipped` set."""
    store = RunStore(Path(output_dir or plan.output_dir))
    executor = executor or LocalExecutor()
    executor.check_output_dir(store.root)
    store.root.mkdir(parents=True, exist_ok=True)
    write_json(store.plan_file, plan.to_dict())
    statuses: dict[str, RunStatus] = {}
    jobs = []
    runs = select_runs(plan.runs(), only)
    for run in runs:
        previous = read_run_status(store, run)
        if previous is not None and (previous.done or not retry_failed):
            statuses[run.id] = dataclasses.replace(previous, skipped=True)
        else:
            jobs.append(Job(plan, run, store))
    for status in executor.run(jobs):
        statuses[status.run] = status
    return {run.id: statuses[run.id] for run in runs if run.id in statuses}
