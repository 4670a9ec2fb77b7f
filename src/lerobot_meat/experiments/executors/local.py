"""The local executor: a plan's jobs one after another in this process, each command a subprocess."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

from lerobot_meat.experiments.executors.base import Executor, Job, dataset_line
from lerobot_meat.experiments.executors.locks import (
    LOCK_WAIT_S,
    LockedRunner,
    RunnerFactory,
    record_dataset_locked,
    run_job_locked,
)
from lerobot_meat.experiments.stages import CommandRunner
from lerobot_meat.experiments.store import DatasetStatus, RunStatus


class LocalExecutor(Executor):
    """Sequential execution in the given order; a task's dataset is recorded before its first job.

    Recordings and jobs hold their directory's lock (`executors.locks`), so several `run` processes may share
    one output directory (`--only` picking different runs, two at a time on a small machine): a second one
    waits for a dataset being recorded, and fails a run another process is running, stage "lock"; a lock found
    taken is logged with its holder.

    Args:
        runner: Starts each command (default: a subprocess that holds the job's lock); tests pass a fake one.
        progress: Show a progress bar over the jobs.
        log: Where the one-line notes about datasets and failures go.
        lock_wait_s: How long a job waits for its run directory's lock.
    """

    def __init__(
        self,
        runner: CommandRunner | None = None,
        progress: bool = True,
        log: Callable[[str], None] = print,
        lock_wait_s: float = LOCK_WAIT_S,
    ):
        self.runner_factory: RunnerFactory = LockedRunner if runner is None else (lambda _fd: runner)
        self.progress = progress
        self.log = log
        self.lock_wait_s = lock_wait_s

    def run(self, jobs: Sequence[Job]) -> Iterator[RunStatus]:
        from tqdm import tqdm

        datasets: dict[str, DatasetStatus] = {}
        desc = f"experiment {jobs[0].plan.name}" if jobs else "experiment"
        bar = tqdm(jobs, desc=desc, unit="run", disable=not self.progress)
        for job in bar:
            bar.set_postfix_str(job.id)
            task = job.run.task
            if task not in datasets:
                # Once per task and call: a recording that failed is not retried for every run.
                datasets[task] = record_dataset_locked(job, task, self.runner_factory, log=self.log)
                self.log(dataset_line(datasets[task]))
            status = run_job_locked(job, datasets[task], self.runner_factory, self.lock_wait_s, self.log)
            if not status.done:
                self.log(f"{job.id}: FAILED at {status.failed_stage} (see {job.store.run_dir(job.run)})")
            yield status
