"""The local executor: a plan's jobs one after another in this process, each command a subprocess."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

from lerobot_meat.experiments.executors.base import Executor, Job, dataset_line, record_dataset, run_job
from lerobot_meat.experiments.stages import CommandRunner, subprocess_runner
from lerobot_meat.experiments.store import DatasetStatus, RunStatus


class LocalExecutor(Executor):
    """Sequential execution in the given order; a task's dataset is recorded before its first job.

    Args:
        runner: Starts each command (default: a subprocess); tests pass a fake one.
        progress: Show a progress bar over the jobs.
        log: Where the one-line notes about datasets and failures go.
    """

    def __init__(
        self,
        runner: CommandRunner = subprocess_runner,
        progress: bool = True,
        log: Callable[[str], None] = print,
    ):
        self.runner = runner
        self.progress = progress
        self.log = log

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
                datasets[task] = record_dataset(job.plan, job.store, task, self.runner)
                self.log(dataset_line(datasets[task]))
            status = run_job(job, datasets[task], self.runner)
            if not status.done:
                self.log(f"{job.id}: FAILED at {status.failed_stage} (see {job.store.run_dir(job.run)})")
            yield status
