"""Locks that keep two processes from ever writing one run directory or one dataset, whatever the executor.

A job holds an exclusive `flock` on its run directory's `.lock` while it runs, and a recording on its
dataset's (`data/<task>.lock`), so a second `lerobot-meat-experiment run` on the same output directory (a
second driver, a shell beside this one, a retry while a lost attempt is still dying) waits instead of
removing or overwriting what the first is writing:

- a recording waits as long as the one holding the lock takes, then finds the dataset complete;
- a job waits `LOCK_WAIT_S`, then fails with stage "lock" without writing a status (the holder owns it);
- the lock is passed on to the commands the job starts, which on Linux are killed when the process that
  started them dies (`PR_SET_PDEATHSIG`), so an orphaned `lerobot-train` can neither outlive the lock nor
  write beside a new attempt.

A file system without a working `flock` (NFS without a lock daemon) is refused at the first lock
(`ExecutorError`); where `fcntl` is missing (Windows) nothing is locked, as in `lerobot_meat.outputs`.
"""

from __future__ import annotations

import ctypes
import errno
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path

from lerobot_meat.experiments.commands import source_run
from lerobot_meat.experiments.executors.base import ExecutorError, Job, record_dataset, run_job
from lerobot_meat.experiments.stages import CommandRunner, subprocess_runner
from lerobot_meat.experiments.store import DatasetStatus, RunStatus, now, read_run_status

try:
    import fcntl
except ImportError:  # Windows: no flock
    fcntl = None

# How long a job waits for its run directory's lock: long enough for a lost attempt's commands to die.
LOCK_WAIT_S = 120.0
PR_SET_PDEATHSIG = 1


class LockTimeoutError(RuntimeError):
    """Another live process holds the lock of a directory this job would write."""


@contextmanager
def directory_lock(
    path: Path, wait_s: float | None = LOCK_WAIT_S, log: Callable[[str], None] | None = None
) -> Iterator[int]:
    """Hold an exclusive `flock` on `path` (created if needed); yields the lock's file descriptor.

    Raises `LockTimeoutError` when the lock stays taken for `wait_s` seconds (None: wait as long as it
    takes), and `ExecutorError` when the file system cannot lock at all. `log` gets one line when the lock
    is found taken, naming its holder. The lock goes when the last process holding the descriptor (this one,
    or a command it was passed to) exits.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = None if wait_s is None else time.monotonic() + wait_s
        told = False
        while fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as error:
                if error.errno not in (errno.EAGAIN, errno.EACCES):
                    code = errno.errorcode.get(error.errno, error.errno)
                    raise ExecutorError(
                        f"cannot lock {path} ({code}: {error.strerror}); the output directory must be on a "
                        "file system with working flock (for NFS: a lock daemon)"
                    ) from error
                if deadline is not None and time.monotonic() > deadline:
                    raise LockTimeoutError(
                        f"{path} is still locked after {wait_s:.0f} s by {_holder(path)}: another process "
                        "writes this directory"
                    ) from error
                if log is not None and not told:
                    how_long = "as long as it takes" if wait_s is None else f"up to {wait_s:.0f} s"
                    log(f"{path} is locked by {_holder(path)}; waiting {how_long}")
                    told = True
                time.sleep(0.5)
        os.ftruncate(fd, 0)
        os.write(fd, f"{socket.gethostname()} {os.getpid()} {now()}\n".encode())
        yield fd
    finally:
        os.close(fd)


def _holder(path: Path) -> str:
    """Who holds a lock, from what its holder wrote into the file ("host pid time")."""
    try:
        host, pid, since = path.read_text().split()
    except (OSError, ValueError):
        return "another process"
    return f"process {pid} on {host} (since {since})"


def _die_with_parent(parent: int) -> Callable[[], None] | None:
    """A `preexec_fn` that has the kernel kill the command when `parent` dies (Linux; None elsewhere)."""
    if not sys.platform.startswith("linux"):
        return None
    libc = ctypes.CDLL(None, use_errno=True)  # looked up before the fork: the child only calls it

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent died between fork and prctl
            os._exit(1)

    return preexec


class LockedRunner:
    """A `CommandRunner` for a locked job: the command inherits the job's directory lock and is killed when
    the process that runs the job dies (Linux), so it cannot outlive the job and write beside a later
    attempt."""

    def __init__(self, lock_fd: int):
        self.lock_fd = lock_fd

    def __call__(self, cmd: Sequence[str], stdout: Path, stderr: Path, timeout: float | None) -> int:
        return subprocess_runner(
            cmd, stdout, stderr, timeout, pass_fds=(self.lock_fd,), preexec_fn=_die_with_parent(os.getpid())
        )


RunnerFactory = Callable[[int], CommandRunner]  # the lock's file descriptor -> the job's command runner


def record_dataset_locked(
    job: Job,
    task: str,
    runner_factory: RunnerFactory = LockedRunner,
    lock_wait_s: float | None = None,
    log: Callable[[str], None] | None = None,
) -> DatasetStatus:
    """`record_dataset` under the dataset's lock. A second process waits as long as the recording (or
    conversion) holding it takes (`lock_wait_s` None, what both executors pass), then finds the dataset
    complete."""
    plan, store = job.plan, job.store
    try:
        with directory_lock(store.dataset_lock(task), lock_wait_s, log) as fd:
            return record_dataset(plan, store, task, runner_factory(fd))
    except LockTimeoutError as error:
        return DatasetStatus(task, "failed", error=str(error))  # not written: the lock holder owns it


def run_job_locked(
    job: Job,
    dataset: DatasetStatus,
    runner_factory: RunnerFactory = LockedRunner,
    lock_wait_s: float = LOCK_WAIT_S,
    log: Callable[[str], None] | None = None,
) -> RunStatus:
    """`run_job` under the run directory's lock, and under the lock of the run whose checkpoint it starts
    from (`start_from`), so that no process rewrites that checkpoint while it is read; a run another attempt
    finished meanwhile is returned as it is."""
    source = source_run(job.plan, job.run)
    try:
        with ExitStack() as held:
            fd = held.enter_context(directory_lock(job.store.run_lock(job.run), lock_wait_s, log))
            previous = read_run_status(job.store, job.run)
            if previous is not None and previous.done:
                previous.skipped = True
                return previous
            if source is not None:
                held.enter_context(directory_lock(job.store.run_lock(source), lock_wait_s, log))
            return run_job(job, dataset, runner_factory(fd))
    except LockTimeoutError as error:
        # Not written: the status belongs to the process that holds the lock.
        return unrecorded_failure(job, "lock", str(error))


def unrecorded_failure(job: Job, stage: str, error: str) -> RunStatus:
    """A failed status for a job whose run directory belongs to someone else (or to no one): not written."""
    run = job.run
    return RunStatus(
        run=run.id,
        status="failed",
        task=run.task,
        model=run.model,
        policy_type=job.plan.models[run.model].type,
        seed=run.seed,
        eval_seed=job.plan.eval.seed,
        finished_at=now(),
        failed_stage=stage,
        error=error,
    )
