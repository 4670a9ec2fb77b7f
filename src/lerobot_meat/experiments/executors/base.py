"""The job-level interface every executor implements, and the two units of work it schedules.

A `Job` is one (task, model, seed) run of a plan. Executors decide where and in what order jobs run; the
work itself is the same everywhere:

- `record_dataset(plan, store, task, runner)` records a task's scripted dataset (once, before that task's
  jobs; skipped when it exists),
- `run_job(job, dataset, runner)` runs the job's stages (train, eval, routing), each skipped when its output
  is complete, and writes the run's `status.json`.

Executors call them under their directory's lock (`executors.locks`: `record_dataset_locked`,
`run_job_locked`), so that no two processes ever write one dataset or one run.

Both take the `CommandRunner` that starts the commands, so an executor can run them wherever it likes and
tests can fake them. Neither raises for a failed command: the failure is recorded in the status they return,
and the plan goes on.
"""

from __future__ import annotations

import shlex
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from lerobot_meat.experiments.plan import Plan, Run
from lerobot_meat.experiments.stages import (
    CommandRunner,
    StageError,
    dataset_stages,
    read_json_object,
    run_stages,
)
from lerobot_meat.experiments.store import (
    DatasetStatus,
    RunStatus,
    RunStore,
    now,
    read_run_status,
    write_dataset_status,
    write_json,
    write_run_status,
)
from lerobot_meat.machine import describe_machine

# What a failed stage may raise besides StageError: a missing or unreadable file, a malformed one.
STAGE_FAILURES = (StageError, OSError, ValueError, KeyError)
SUMMARY_KEYS = ("n_episodes", "n_success", "n_saved", "success_rate")


def dataset_line(dataset: DatasetStatus) -> str:
    """The one line an executor logs about a task's dataset."""
    if not dataset.done:
        return f"dataset {dataset.task}: recording FAILED, its runs are marked failed ({dataset.error})"
    if dataset.n_success is None:  # converted: no scripted successes to count
        return f"dataset {dataset.task}: {dataset.n_saved} episodes converted"
    return (
        f"dataset {dataset.task}: {dataset.n_saved} episodes saved, "
        f"{dataset.n_success}/{dataset.n_episodes} scripted successes"
    )


def dataset_summary(path) -> dict:
    """The summary keys of a recorded dataset (`scripted_summary.json`), or of a converted one (its
    `meta/info.json`: episodes converted, no scripted successes)."""
    summary = read_json_object(path)
    if "total_episodes" in summary and "n_saved" not in summary:
        summary = {"n_episodes": summary["total_episodes"], "n_saved": summary["total_episodes"]}
    return {key: summary.get(key) for key in SUMMARY_KEYS}


@dataclass(frozen=True)
class Job:
    """One (task, model, seed) run of a plan, with the output store it writes to."""

    plan: Plan
    run: Run
    store: RunStore

    @property
    def id(self) -> str:
        return self.run.id


def record_dataset(plan: Plan, store: RunStore, task: str, runner: CommandRunner) -> DatasetStatus:
    """Record (or convert) the task's dataset, and its held-out episodes when the plan measures chunk errors,
    unless they are complete; returns (and writes) its status."""
    stages = dataset_stages(plan, store, task)
    main = stages[0]
    if all(stage.is_complete() for stage in stages):
        return DatasetStatus(task, "done", skipped=True, **dataset_summary(main.output))
    logs = store.dataset_logs(task)
    logs.mkdir(parents=True, exist_ok=True)
    (logs / "command.txt").write_text("".join(shlex.join(stage.command) + "\n" for stage in stages))
    started = now()
    try:
        durations = [stage.run(runner, logs, plan.timeout_s).duration_s for stage in stages]
        status = DatasetStatus(
            task,
            "done",
            main.command,
            started,
            duration_s=sum(d for d in durations if d is not None),
            machine=describe_machine(),
            **dataset_summary(main.output),
        )
    except STAGE_FAILURES as error:
        status = DatasetStatus(
            task, "failed", main.command, started, error=str(error), machine=describe_machine()
        )
    status.finished_at = now()
    write_dataset_status(store, status)
    return status


def run_job(job: Job, dataset: DatasetStatus, runner: CommandRunner) -> RunStatus:
    """Run the job's stages in order, skipping complete ones; writes and returns the run's status.

    A failed `dataset` fails the job at stage "dataset" without running anything.
    """
    plan, run, store = job.plan, job.run, job.store
    directory = store.run_dir(run)
    directory.mkdir(parents=True, exist_ok=True)
    stages = run_stages(plan, store, run)
    write_json(
        directory / "commands.json",
        {stage.name: {"argv": stage.command, "shell": shlex.join(stage.command)} for stage in stages},
    )
    previous = read_run_status(store, run)
    status = RunStatus(
        run=run.id,
        status="failed",
        task=run.task,
        model=run.model,
        policy_type=plan.models[run.model].type,
        seed=run.seed,
        eval_seed=plan.eval.seed,
        started_at=now(),
        attempts=(previous.attempts if previous else 0) + 1,
        machine=describe_machine(),
    )
    current = "dataset"
    try:
        if not dataset.done:
            raise StageError(f"dataset recording failed: {dataset.error or 'unknown error'}")
        for stage in stages:
            current = stage.name
            result = stage.run(runner, directory, plan.timeout_s)
            if result.skipped:
                status.skipped_stages.append(stage.name)
            else:
                status.durations_s[stage.name] = result.duration_s
        status.status = "done"
    except STAGE_FAILURES as error:
        status.failed_stage, status.error = current, str(error)
    if "train" in status.skipped_stages and previous is not None:
        status.machine = previous.machine  # the checkpoint is an earlier attempt's, and so is its machine
    status.finished_at = now()
    write_run_status(store, run, status)
    return status


class ExecutorError(RuntimeError):
    """An executor cannot run here: bad settings, an unreachable cluster, an unusable output directory."""


class Executor(ABC):
    """Runs a plan's jobs and reports each one's status.

    An implementation must record a job's task dataset (`record_dataset_locked`, at most once per task per
    call) before the job runs, run every job with `run_job_locked`, and yield each job's `RunStatus` when
    the job ends, in any order. Jobs are independent once their dataset exists, so they may run
    concurrently, except that a job whose model starts from another's checkpoint (`start_from`) must wait
    for that run, which the plan lists (and the local executor runs) first.
    """

    def check_output_dir(self, root: Path) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Raise `ExecutorError` when the jobs cannot write under `root` (called before any writing)."""

    @abstractmethod
    def run(self, jobs: Sequence[Job]) -> Iterator[RunStatus]:
        """Execute `jobs`, yielding each job's status as it finishes."""
