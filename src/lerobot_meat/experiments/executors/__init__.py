"""Executors run a plan's jobs: `base` holds the interface and the units of work, `local` runs them here."""

from lerobot_meat.experiments.executors.base import Executor, Job, record_dataset, run_job
from lerobot_meat.experiments.executors.local import LocalExecutor

__all__ = ["Executor", "Job", "LocalExecutor", "record_dataset", "run_job"]
