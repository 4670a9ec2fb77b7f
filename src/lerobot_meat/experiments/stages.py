"""One resumable stage abstraction, used for the dataset, train, eval and routing steps of a plan.

A `Stage` is a command and the file that proves it finished. Running a stage:

1. skips it when its output exists and verifies (a finished stage of an interrupted or failed run),
2. removes what an earlier attempt may have left half-written (`lerobot-train` refuses an existing output
   directory without `--resume`, and a half-written eval or routing folder must not be read as results),
3. runs the command through an injectable `CommandRunner` (tests pass a fake one),
4. verifies the output, and copies it into place when the command writes it elsewhere.

A stage that fails raises `StageError`, whose message holds the command's stderr tail.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.evaluation.stage_success import max_rewards_from_eval_info
from lerobot_meat.experiments.commands import (
    dataset_command,
    record_command,
    run_commands,
    source_run,
    start_checkpoint,
)
from lerobot_meat.experiments.plan import Plan, Run
from lerobot_meat.experiments.store import STDERR_TAIL, RunStore

# Runs one command with its stdout / stderr written to the two files and returns its exit code.
CommandRunner = Callable[[Sequence[str], Path, Path, float | None], int]
TIMEOUT_EXIT_CODE = 124  # what coreutils' `timeout` returns, so logs read the same either way


def subprocess_runner(
    cmd: Sequence[str], stdout: Path, stderr: Path, timeout: float | None, **popen: Any
) -> int:
    """Run `cmd` as a subprocess (MUJOCO_GL defaults to egl: the CLIs render headless); `popen` goes to
    `subprocess.run` as it is (an executor's `pass_fds`, `preexec_fn`)."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with stdout.open("w") as out, stderr.open("w") as err:
        try:
            return subprocess.run(
                list(cmd), stdout=out, stderr=err, env=env, timeout=timeout, check=False, **popen
            ).returncode
        except subprocess.TimeoutExpired:
            err.write(f"\n[lerobot-meat-experiment] killed after {timeout} s\n")
            return TIMEOUT_EXIT_CODE


class StageError(RuntimeError):
    """A stage's command failed or wrote no valid output; the message says which and why."""


@dataclass(frozen=True)
class StageResult:
    name: str
    skipped: bool  # the output was already complete; nothing ran
    duration_s: float | None = None


def _tail(path: Path, n: int = 2000) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError:
        return ""


def _remove(path: Path) -> None:
    # A dataset folder may be a symlink to another plan's dataset: unlink the link, never its target.
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


@dataclass(frozen=True)
class Stage:
    """A command and the file that proves it finished.

    Attributes:
        name: Names the stage in a status and its logs (`<name>.stdout.log`, `<name>.stderr.log`).
        command: The argv to run.
        output: The file whose presence and validity mean the stage is done.
        verify: Raises (OSError, ValueError, KeyError) when a file is not a complete output.
        partial: What an attempt leaves behind that the next one must not find; removed before running.
        produced: Where the command writes the output, when that is not `output` itself; the file is
            verified there and then copied to `output`.
        requires: Files another run writes that the command reads (a checkpoint it starts from); a missing
            one fails the stage before anything runs, naming `required_from` (that run).
    """

    name: str
    command: list[str]
    output: Path
    verify: Callable[[Path], object]
    partial: tuple[Path, ...] = ()
    produced: Path | None = None
    requires: tuple[Path, ...] = ()
    required_from: str = ""

    def is_complete(self) -> bool:
        try:
            self.verify(self.output)
        except (OSError, ValueError, KeyError, IndexError):
            return False
        return True

    def run(self, runner: CommandRunner, log_dir: Path, timeout: float | None = None) -> StageResult:
        """Skip, clean, run and verify (see the module docstring); raises `StageError` on failure."""
        if self.is_complete():
            return StageResult(self.name, skipped=True)
        missing = [str(path) for path in self.requires if not path.is_file()]
        if missing:
            raise StageError(
                f"{self.name} needs {', '.join(missing)}, which is not there: run {self.required_from} first"
            )
        for path in self.partial:
            _remove(path)
        log_dir.mkdir(parents=True, exist_ok=True)
        stderr = log_dir / f"{self.name}.stderr.log"
        start = time.monotonic()
        code = runner(self.command, log_dir / f"{self.name}.stdout.log", stderr, timeout)
        if code != 0:
            raise StageError(f"{self.name} exited with code {code}{STDERR_TAIL}\n{_tail(stderr)}")
        produced = self.produced or self.output
        try:
            self.verify(produced)
        except (OSError, ValueError, KeyError, IndexError) as error:
            raise StageError(f"{self.name} exited 0 but wrote no valid {produced}: {error}") from error
        if produced != self.output:
            tmp = self.output.with_name(self.output.name + ".tmp")
            shutil.copyfile(produced, tmp)
            tmp.replace(self.output)
        return StageResult(self.name, skipped=False, duration_s=round(time.monotonic() - start, 1))


# --- verification of the CLIs' outputs --------------------------------------------------------------------
def _is_file(path: Path) -> None:
    if not path.is_file():
        raise FileNotFoundError(f"no file {path}")


def read_json_object(path: Path) -> dict:
    data = json.loads(path.read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path} does not hold a JSON object")
    return data


def read_routing_row(path: Path) -> dict:
    """Table 3's first row from `lerobot-meat-routing`'s `table3.json` (a list of rows)."""
    rows = json.loads(path.read_text())
    if not isinstance(rows, list) or not rows or not isinstance(rows[0], dict):
        raise ValueError(f"{path} does not hold a list of Table 3 rows")
    return rows[0]


# --- the plan's stages ------------------------------------------------------------------------------------
def dataset_stage(plan: Plan, store: RunStore, task: str) -> Stage:
    root = store.dataset_root(task)
    # The recorder writes its summary last and renames the folder into place: a summary means a complete
    # dataset. `--overwrite` replaces an incomplete one, so nothing is removed here (the folder may be a
    # link to another plan's dataset).
    if task in plan.dataset.source:
        # The converter moves the dataset into place only once it is complete.
        return Stage(
            "convert", dataset_command(plan, store, task), root / "meta" / "info.json", read_json_object
        )
    return Stage(
        "record", record_command(plan, store, task), root / "scripted_summary.json", read_json_object
    )


def dataset_stages(plan: Plan, store: RunStore, task: str) -> list[Stage]:
    """The task's dataset stage, then the held-out episodes' when the plan measures chunk errors."""
    stages = [dataset_stage(plan, store, task)]
    if plan.chunk_error.enabled:
        summary = store.heldout_root(task) / "scripted_summary.json"
        stages.append(
            Stage(
                "record_heldout", record_command(plan, store, task, heldout=True), summary, read_json_object
            )
        )
    return stages


def run_stages(plan: Plan, store: RunStore, run: Run) -> list[Stage]:
    """The run's stages in execution order: (upcycle,) train, eval(s), (chunk_error,) and routing for MEAT
    runs."""
    directory = store.run_dir(run)
    commands = run_commands(plan, store, run)
    source = source_run(plan, run)
    start = (start_checkpoint(plan, store, source) / "model.safetensors",) if source is not None else ()
    source_id = source.id if source is not None else ""
    stages = []
    if "upcycle" in commands:
        # The upcycler writes its directory complete or not at all.
        upcycled = directory / "upcycled"
        stages.append(
            Stage(
                "upcycle",
                commands["upcycle"],
                upcycled / "config.json",
                _is_file,
                requires=start,
                required_from=source_id,
            )  # fmt: skip
        )
        start = (upcycled / "model.safetensors",)
    stages += [
        Stage(
            "train",
            commands["train"],
            store.checkpoint(run) / "config.json",
            _is_file,
            (directory / "train",),
            requires=start,
            required_from=source_id,
        ),
    ]
    # The final checkpoint's evaluation: of the run's task, or one per task of its group (`eval.<task>`).
    stages += [
        Stage(
            name,
            commands[name],
            directory / f"{name}_info.json",
            max_rewards_from_eval_info,  # fails loudly on a file without per-episode rewards
            (directory / name,),
            produced=directory / name / "eval_info.json",
        )
        for name in commands
        if name == "eval" or name.startswith("eval.")
    ]
    for name in (name for name in commands if name.startswith("eval_")):
        # An intermediate checkpoint's evaluation, before the final one.
        stages.insert(
            -1,
            Stage(
                name,
                commands[name],
                directory / f"{name}_info.json",
                max_rewards_from_eval_info,
                (directory / name,),
                produced=directory / name / "eval_info.json",
            ),
        )
    if "chunk_error" in commands:
        # The command writes its file atomically: one that exists is complete.
        stages.append(
            Stage("chunk_error", commands["chunk_error"], directory / "chunk_error.json", ChunkErrors.load)
        )
    if "routing" in commands:
        table3 = directory / "routing" / "table3.json"
        stages.append(
            Stage("routing", commands["routing"], table3, read_routing_row, (directory / "routing",))
        )
    return stages
