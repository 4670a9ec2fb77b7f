"""The Ray executor: a plan's jobs as Ray tasks on a cluster, each with the CPUs and GPUs it asks for.

The driver (the `lerobot-meat-experiment run --executor.type=ray` process) connects to a cluster, or starts a
local one, and then:

1. submits one recording task per plan task (`record_dataset_locked`: skipped when the dataset is
   complete),
2. submits that task's jobs only once its recording has ended, at most `max_parallel` jobs at a time, and
   a job that starts from another run's checkpoint (`start_from`) only once that run has ended,
3. yields each job's `RunStatus` as it ends, with a progress bar over the jobs and a line per job.

Each job runs on a worker with `run_job_locked`, the local executor's unit of work, so a run's stages,
commands, outputs and `status.json` are the same whichever executor ran it. Workers write into the output
directory themselves, so it must be storage every node sees at the same absolute path.

Nothing is lost when a driver or worker dies, and no two processes ever write one directory:

- jobs and recordings run under their directory's lock (`executors.locks`, as with the local executor), so a
  second driver, or a retry while a lost attempt is still dying, waits; the commands a job starts hold the
  lock too and are killed when their worker dies (Linux);
- Ctrl-C on the driver cancels (kills) every outstanding task; a run is marked done only by the job that
  finished its last stage, so an interrupted run is retried by the next invocation.

`ray` is imported inside this module's functions only: the package imports without it.
"""

from __future__ import annotations

import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from lerobot_meat.experiments.commands import source_run
from lerobot_meat.experiments.executors.base import Executor, ExecutorError, Job, dataset_line
from lerobot_meat.experiments.executors.locks import (
    LOCK_WAIT_S,
    LockedRunner,
    RunnerFactory,
    record_dataset_locked,
    run_job_locked,
    unrecorded_failure,
)
from lerobot_meat.experiments.store import DatasetStatus, RunStatus
from lerobot_meat.extras import missing_extra

# A Ray task that dies with its worker (OOM kill, lost node) is retried this often by Ray itself; a failed
# command is not a Ray failure and is recorded by the job, as the local executor does.
MAX_RETRIES = 1
ADDRESS_CHECK_TIMEOUT_S = 5.0


def import_ray() -> Any:
    """`ray`, or an ImportError naming the `ray` extra."""
    try:
        import ray
    except ImportError as error:
        raise missing_extra("ray", error) from error
    return ray


def check_address(address: str | None, timeout_s: float = ADDRESS_CHECK_TIMEOUT_S) -> None:
    """Fail fast on a cluster address nothing answers at (Ray itself retries for a minute and more).

    `None`, "auto" and "local" are left to `ray.init`; "host:port" and "ray://host:port" must accept a
    TCP connection within `timeout_s`.
    """
    if address in (None, "auto", "local"):
        return
    host_port = address.removeprefix("ray://")
    host, sep, port = host_port.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ExecutorError(
            f"--executor.ray_address={address} is not an address: give HOST:PORT of the head node "
            f"(ray start --head prints it), ray://HOST:PORT for Ray Client, 'auto' or 'local'"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as error:
        raise ExecutorError(
            f"no Ray cluster answers at --executor.ray_address={address} ({error}); start one with "
            f"`ray start --head` on the head node, or leave --executor.ray_address out to start a local one"
        ) from error


def check_output_dir(root: Path) -> None:
    """The output directory must be an existing absolute path: every worker writes there itself."""
    if not root.is_absolute():
        raise ExecutorError(
            f"--output_dir={root} is relative; the Ray executor needs an absolute path on storage "
            f"that every node of the cluster mounts at the same place (e.g. /mnt/shared/experiments/<plan>)"
        )
    if not root.is_dir():
        raise ExecutorError(
            f"--output_dir={root} does not exist; create it on the shared storage first (mkdir -p), "
            f"so that a typo in a mount point is not taken for a new, node-local directory"
        )


# --- the driver side --------------------------------------------------------------------------------------
@contextmanager
def ctrl_c_flag() -> Iterator[threading.Event]:
    """An event that Ctrl-C (SIGINT) sets while the driver schedules, besides raising KeyboardInterrupt.

    Ray checks for signals while `ray.wait` blocks and can consume the KeyboardInterrupt raised there, so the
    driver would go on as if nothing happened; the event keeps the interrupt for the loop to raise. Outside
    the main thread (where no handler can be installed) the event is never set. The handler stays installed
    while the scheduling generator is suspended at a `yield`, where it raises KeyboardInterrupt as Python's
    own does.
    """
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield event
        return

    def interrupt(signum: int, frame: Any) -> None:
        event.set()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, interrupt)
    try:
        yield event
    finally:
        signal.signal(signal.SIGINT, previous)


def _take_startable(ready: deque[tuple[Job, DatasetStatus]], unfinished: set[str]):
    """Pop the first ready job that does not start from the checkpoint of a run still unfinished here."""
    for index, (job, dataset) in enumerate(ready):
        source = source_run(job.plan, job.run)
        if source is None or source.id not in unfinished:
            del ready[index]
            return job, dataset
    return None


def _write_above_bar(line: str) -> None:
    from tqdm import tqdm

    tqdm.write(line)


class RayExecutor(Executor):
    """Jobs as Ray tasks: recordings first (one per plan task), then each task's jobs, concurrently.

    Args:
        address: The cluster (`ray.init`'s address: HOST:PORT, ray://HOST:PORT, "auto"); None connects to
            the cluster RAY_ADDRESS names or starts a local one. Ignored when Ray is already initialized.
        gpus_per_run: GPUs each job reserves (fractions share a GPU); None: 1 when the plan trains on
            CUDA, else 0.
        cpus_per_run: CPUs each job, and each recording, reserves.
        max_parallel: At most this many jobs submitted at once (None: all; Ray queues them by resources).
        progress: Show a progress bar over the jobs.
        log: Where the line per finished job and per dataset goes (default: stdout, above the bar).
        runner_factory: The lock's file descriptor -> the runner that starts a job's commands on the worker
            (tests wrap `LockedRunner` to start fake CLIs).
        init_kwargs: More `ray.init` arguments when this executor connects or starts the cluster.
        lock_wait_s: How long a job waits for its run directory's lock.
    """

    def __init__(
        self,
        address: str | None = None,
        gpus_per_run: float | None = None,
        cpus_per_run: float = 1.0,
        max_parallel: int | None = None,
        progress: bool = True,
        log: Callable[[str], None] | None = None,
        runner_factory: RunnerFactory = LockedRunner,
        init_kwargs: dict[str, Any] | None = None,
        lock_wait_s: float = LOCK_WAIT_S,
    ):
        if gpus_per_run is not None and gpus_per_run < 0:
            raise ExecutorError(f"gpus_per_run must be >= 0, got {gpus_per_run}")
        if cpus_per_run <= 0:
            raise ExecutorError(f"cpus_per_run must be > 0, got {cpus_per_run}")
        if max_parallel is not None and max_parallel < 1:
            raise ExecutorError(f"max_parallel must be >= 1, got {max_parallel}")
        self.ray = import_ray()  # a missing extra fails here, before anything is written
        check_address(address)
        self.address = address
        self.gpus_per_run = gpus_per_run
        self.cpus_per_run = cpus_per_run
        self.max_parallel = max_parallel
        self.progress = progress
        self.log = log or _write_above_bar
        self.runner_factory = runner_factory
        self.init_kwargs = init_kwargs or {}
        self.lock_wait_s = lock_wait_s

    def check_output_dir(self, root: Path) -> None:
        check_output_dir(root)

    def run(self, jobs: Sequence[Job]) -> Iterator[RunStatus]:
        if not jobs:
            return
        check_output_dir(jobs[0].store.root)
        ray = self.ray
        started_here = not ray.is_initialized()
        if started_here:
            try:
                ray.init(address=self.address, **self.init_kwargs)
            except ConnectionError as error:
                message = f"cannot connect to the Ray cluster at {self.address!r}: {error}"
                raise ExecutorError(message) from error
        try:
            yield from self._schedule(jobs)
        finally:
            if started_here:
                ray.shutdown()

    def _gpus(self, job: Job) -> float:
        if self.gpus_per_run is not None:
            return self.gpus_per_run
        return 1.0 if str(job.plan.train.device).startswith("cuda") else 0.0

    def _schedule(self, jobs: Sequence[Job]) -> Iterator[RunStatus]:
        from tqdm import tqdm

        ray = self.ray
        record = ray.remote(record_dataset_locked)
        remote_job = ray.remote(run_job_locked)
        by_task: dict[str, list[Job]] = {}
        for job in jobs:
            by_task.setdefault(job.run.task, []).append(job)
        recordings: dict[Any, str] = {}
        for task, task_jobs in by_task.items():
            options = record.options(
                name=f"record {task}", num_cpus=self.cpus_per_run, max_retries=MAX_RETRIES
            )
            # a live recording holds its lock for as long as it takes: wait for it without a deadline
            recordings[options.remote(task_jobs[0], task, self.runner_factory, None)] = task
        ready: deque[tuple[Job, DatasetStatus]] = deque()
        running: dict[Any, Job] = {}
        counts = {"done": 0, "failed": 0}
        submitted: dict[str, float] = {}  # job id -> when it was handed to Ray
        unfinished = {job.id for job in jobs}  # a job starting from another's checkpoint waits for it
        desc = f"experiment {jobs[0].plan.name} (ray)"
        bar = tqdm(total=len(jobs), desc=desc, unit="run", disable=not self.progress)
        try:
            with ctrl_c_flag() as interrupted:
                while recordings or ready or running:
                    while self.max_parallel is None or len(running) < self.max_parallel:
                        if (startable := _take_startable(ready, unfinished)) is None:
                            break
                        job, dataset = startable
                        options = remote_job.options(
                            name=f"run {job.id}",  # what the dashboard lists
                            num_cpus=self.cpus_per_run,
                            num_gpus=self._gpus(job),
                            max_retries=MAX_RETRIES,
                        )
                        running[options.remote(job, dataset, self.runner_factory, self.lock_wait_s)] = job
                        submitted[job.id] = time.time()
                    self._show(bar, counts, running.values(), submitted, len(ready))
                    finished, _ = ray.wait([*recordings, *running], num_returns=1, timeout=1.0)
                    if interrupted.is_set():
                        raise KeyboardInterrupt
                    for ref in finished:
                        if ref in recordings:
                            task = recordings.pop(ref)
                            dataset = self._dataset_result(ref, by_task[task][0], task)
                            ready.extend((job, dataset) for job in by_task[task])
                            continue
                        job = running.pop(ref)
                        unfinished.discard(job.id)
                        status = self._job_result(ref, job)
                        counts["done" if status.done else "failed"] += 1
                        bar.update(1)
                        self._show(bar, counts, running.values(), submitted, len(ready))
                        self._log_job(job, status)
                        yield status
        except BaseException:
            # Ctrl-C, or the caller stopped iterating: kill what is still queued or running. Those runs
            # keep the status they had, so the next invocation retries them.
            for ref in [*recordings, *running]:
                ray.cancel(ref, force=True)
            raise
        finally:
            bar.close()

    @staticmethod
    def _show(bar: Any, counts: dict[str, int], jobs: Iterable[Job], submitted: dict[str, float], held: int):
        """done / failed / running / queued on the bar. A submitted job is running once a worker has taken
        its run directory's lock (which writes the lock file); until then it waits for resources, as do the
        `held` jobs that `max_parallel` keeps on the driver."""
        jobs = list(jobs)
        started = 0
        for job in jobs:
            with suppress(OSError):
                lock = job.store.run_lock(job.run)
                started += lock.stat().st_mtime >= submitted[job.id] - 1  # 1 s of file-system clock slack
        bar.set_postfix(counts, running=started, queued=len(jobs) - started + held)

    def _dataset_result(self, ref: Any, job: Job, task: str) -> DatasetStatus:
        try:
            dataset = self.ray.get(ref)
        except self.ray.exceptions.RayError as error:
            dataset = DatasetStatus(task, "failed", error=f"the recording's Ray task failed: {error}")
        self.log(dataset_line(dataset))
        return dataset

    def _job_result(self, ref: Any, job: Job) -> RunStatus:
        try:
            return self.ray.get(ref)
        except self.ray.exceptions.RayError as error:
            # The worker died (twice, with Ray's retry): the job could not write a status, and this
            # driver does not write one for it; the next invocation retries the run.
            return unrecorded_failure(job, "ray", f"the job's Ray task failed: {error}")

    def _log_job(self, job: Job, status: RunStatus) -> None:
        where = job.store.run_dir(job.run)
        if status.done:
            took = sum(status.durations_s.values())
            self.log(f"{job.id}: done in {took:.0f} s ({', '.join(status.durations_s) or 'all skipped'})")
        else:
            self.log(f"{job.id}: FAILED at {status.failed_stage} (see {where})")
