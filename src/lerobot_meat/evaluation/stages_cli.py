"""`lerobot-meat-stages`: the paper's stage-wise success table from `lerobot-eval` outputs.

    lerobot-meat-stages --eval_info='[outputs/eval/seed0/eval_info.json,outputs/eval/seed1/eval_info.json]' \\
        --task=transfer_cube --label=MEAT --output_dir=outputs/stages
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_meat.command_line import Command, CommandError
from lerobot_meat.evaluation.stage_success import (
    aggregate_runs,
    max_rewards_from_eval_info,
    subtask_rates,
    to_markdown,
)
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs
from lerobot_meat.tasks import TASKS

FORMATS = ("markdown", "json")


@dataclass
class StagesConfig:
    eval_info: list[Path]  # eval_info.json files, one per run / seed
    task: str  # the task whose stages the rewards count
    format: str = "markdown"  # markdown or json
    label: str = "model"  # the row label in the Markdown table
    output_dir: Path | None = None  # also write stages.md (or stages.json) here
    subtask_log: Path | None = None  # franka_kitchen: the env's --env.subtask_log, for per-subtask rates

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"--task must be one of {sorted(TASKS)}, got {self.task!r}")
        if self.format not in FORMATS:
            raise ValueError(f"--format must be one of {list(FORMATS)}, got {self.format!r}")
        if not self.eval_info:
            raise ValueError("--eval_info needs at least one eval_info.json")

    @property
    def output_file(self) -> Path | None:
        suffix = "md" if self.format == "markdown" else "json"
        return None if self.output_dir is None else Path(self.output_dir) / f"stages.{suffix}"


def stage_table(config: StagesConfig) -> None:
    missing = [str(path) for path in config.eval_info if not Path(path).is_file()]
    if missing:
        raise CommandError(f"--eval_info: file(s) not found: {missing}")
    if config.subtask_log is not None and not Path(config.subtask_log).is_file():
        raise CommandError(f"--subtask_log: no file {config.subtask_log}")
    if config.output_file is not None:
        try:
            check_outside_inputs(config.output_file, [*config.eval_info, config.subtask_log], "--output_dir")
        except OutputConflictError as error:
            raise CommandError(str(error)) from error
    try:
        table = aggregate_runs([max_rewards_from_eval_info(path) for path in config.eval_info], config.task)
        subtasks = subtask_rates(config.subtask_log) if config.subtask_log else None
    except ValueError as error:
        raise CommandError(str(error)) from error
    if config.format == "markdown":
        text = to_markdown(table, config.label) + ("\n" + subtasks.to_markdown() if subtasks else "")
    else:
        extra = {"subtasks": asdict(subtasks)} if subtasks else {}
        text = json.dumps({**table.to_dict(), **extra}, indent=2)
    print(text)
    if config.output_file is not None:
        config.output_file.parent.mkdir(parents=True, exist_ok=True)
        config.output_file.write_text(text)


COMMAND = Command(
    prog="lerobot-meat-stages",
    config_class=StagesConfig,
    run=stage_table,
    description="Stage-wise success (Table 1) from eval_info.json files.",
    exit_status="exit status: 0 when the table is printed (and written), 2 for a bad flag, a missing or "
    "malformed file, or an --output_dir that holds one of the inputs (one line), 130 on Ctrl-C.",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
