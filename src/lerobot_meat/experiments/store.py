"""Where a plan's outputs live, and the status records written there.

    <output_dir>/plan.json                        the plan with every default written out
    <output_dir>/data/<task>/                     the task's scripted dataset (LeRobotDataset)
    <output_dir>/data/<task>.status.json          its recording status
    <output_dir>/data/<task>.logs/                the recorder's command and stdout / stderr
    <output_dir>/data/<task>.lock                 held while the dataset is recorded (`executors.locks`)
    <output_dir>/runs/<task>/<model>/seed_<seed>/ one run: commands.json, status.json, <stage>.std*.log,
                                                  train/, eval/, eval_info.json, routing/, and .lock, held
                                                  while a job writes the run
    <output_dir>/results.{json,md}                the aggregated tables

Every JSON file is written next to its target and renamed into place, so an interrupted invocation never
leaves half a status file that a later one would misread.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from lerobot_meat.experiments.plan import Run
from lerobot_meat.machine import Machine

CHECKPOINT = Path("train") / "checkpoints" / "last" / "pretrained_model"
Record = TypeVar("Record", bound="_StatusRecord")


@dataclass(frozen=True)
class RunStore:
    """Where everything of a plan goes under one output directory (the run store)."""

    root: Path

    @property
    def plan_file(self) -> Path:
        return self.root / "plan.json"

    @property
    def results_json(self) -> Path:
        return self.root / "results.json"

    @property
    def results_md(self) -> Path:
        return self.root / "results.md"

    def dataset_root(self, task: str) -> Path:
        return self.root / "data" / task

    def heldout_root(self, task: str) -> Path:
        """The held-out scripted episodes of the chunk-error stage."""
        return self.root / "data" / f"{task}_heldout"

    def dataset_status(self, task: str) -> Path:
        return self.root / "data" / f"{task}.status.json"

    def dataset_logs(self, task: str) -> Path:
        return self.root / "data" / f"{task}.logs"

    def dataset_lock(self, task: str) -> Path:
        """Held while the task's dataset is recorded (`executors.locks`)."""
        return self.root / "data" / f"{task}.lock"

    def run_dir(self, run: Run) -> Path:
        return self.root / "runs" / run.task / run.model / f"seed_{run.seed}"

    def run_lock(self, run: Run) -> Path:
        """Held while a job writes the run directory (`executors.locks`)."""
        return self.run_dir(run) / ".lock"

    def checkpoint(self, run: Run) -> Path:
        return self.run_dir(run) / CHECKPOINT

    def checkpoint_at(self, run: Run, step: int, total_steps: int) -> Path:
        """The checkpoint lerobot-train saved at `step` (its folder name: at least 6 digits, zero-padded)."""
        name = f"{step:0{max(6, len(str(total_steps)))}d}"
        return self.run_dir(run) / "train" / "checkpoints" / name / "pretrained_model"


STDERR_TAIL = "; stderr tail:"  # ends the first line of a failed command's error, before its stderr


def error_line(error: str | None) -> str:
    """A failure's message as one line. Where a command's stderr follows its first line (the stage and its
    exit code), that stderr's last line: the real error is there, as argparse prints its usage text first
    and a traceback its frames first, so the start of the tail says nothing."""
    lines = [line.strip() for line in (error or "").splitlines() if line.strip()]
    if len(lines) > 1 and lines[0].endswith(STDERR_TAIL):
        return f"{lines[0].removesuffix(STDERR_TAIL)}: {lines[-1]}"
    return " ".join(lines)


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def write_text_atomically(path: Path, text: str) -> None:
    """Write `text` through a temporary file of this writer's own, renamed over the target (two processes
    writing one file never see each other's half-written one)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as file:
            file.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    """Write `data` as JSON atomically (`write_text_atomically`)."""
    write_text_atomically(path, json.dumps(data, indent=2, default=str) + "\n")


class _StatusRecord:
    """What the status records share: `done`, and their JSON, which leaves out `skipped` (a property of one
    invocation) and the `OPTIONAL` fields that are unset. Files are read back leniently: hand-written or
    older ones may lack keys or hold more."""

    OPTIONAL: ClassVar[tuple[str, ...]] = ()
    status: str  # "done" or "failed"; declared by each record's dataclass

    @property
    def done(self) -> bool:
        return self.status == "done"

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        del data["skipped"]
        for key in self.OPTIONAL:
            if data[key] is None:
                del data[key]
        return data

    @classmethod
    def from_dict(cls: type[Record], data: dict[str, Any]) -> Record:
        names = {f.name for f in fields(cls) if f.init}
        values = {key: value for key, value in data.items() if key in names}
        if "machine" in values:  # a record of its own; anything but an object reads as unknown
            machine = values["machine"]
            values["machine"] = Machine.from_dict(machine) if isinstance(machine, dict) else None
        return cls(**values)


@dataclass
class RunStatus(_StatusRecord):
    """`status.json` of one run. `done` runs are skipped by later invocations; `failed` ones say where."""

    OPTIONAL: ClassVar[tuple[str, ...]] = ("failed_stage", "error", "machine")

    run: str
    status: str  # "done" or "failed"
    task: str = ""
    model: str = ""
    policy_type: str = ""
    seed: int | None = None
    eval_seed: int | None = None
    started_at: str | None = None
    finished_at: str | None = None
    attempts: int = 0
    durations_s: dict[str, float] = field(default_factory=dict)
    skipped_stages: list[str] = field(default_factory=list)
    failed_stage: str | None = None
    error: str | None = None
    # where the run was trained (`machine.describe_machine`): this attempt's machine, or an earlier one's
    # when this attempt found the training done; None where unknown (older status files)
    machine: Machine | None = None
    # Not written: true when this invocation left the run as it was (finished, or failed and not retried).
    skipped: bool = field(default=False, compare=False)


@dataclass
class DatasetStatus(_StatusRecord):
    """`data/<task>.status.json`: how the task's scripted dataset was recorded (or why it failed)."""

    OPTIONAL: ClassVar[tuple[str, ...]] = ("error", "machine")

    task: str
    status: str  # "done" or "failed"
    command: list[str] = field(default_factory=list)
    started_at: str | None = None
    finished_at: str | None = None
    duration_s: float | None = None
    n_episodes: int | None = None
    n_success: int | None = None
    n_saved: int | None = None
    success_rate: float | None = None
    error: str | None = None
    machine: Machine | None = None  # where it was recorded, as in `RunStatus`
    skipped: bool = field(default=False, compare=False)  # not written: the dataset existed


def _read(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def read_run_status(store: RunStore, run: Run) -> RunStatus | None:
    """The run's status, or None when it has none yet (never run, or its status file is unreadable)."""
    data = _read(store.run_dir(run) / "status.json")
    return None if data is None or "status" not in data else RunStatus.from_dict({"run": run.id, **data})


def write_run_status(store: RunStore, run: Run, status: RunStatus) -> None:
    write_json(store.run_dir(run) / "status.json", status.to_dict())


def read_dataset_status(store: RunStore, task: str) -> DatasetStatus | None:
    data = _read(store.dataset_status(task))
    return None if data is None or "status" not in data else DatasetStatus.from_dict({"task": task, **data})


def write_dataset_status(store: RunStore, status: DatasetStatus) -> None:
    write_json(store.dataset_status(status.task), status.to_dict())
