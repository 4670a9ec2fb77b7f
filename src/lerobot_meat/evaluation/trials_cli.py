"""`lerobot-meat-trials`: mark real Lite 6 trials as they run, then print the paper's Table 4 / 5 and Fig. 12.

    lerobot-meat-trials add --log=trials.jsonl --task=lite6_chopsticks --model=MEAT --stage=put_1 \\
        --efforts='[2,1]'
    lerobot-meat-trials report --log=trials.jsonl --table=table4 --output_dir=outputs/trials
    lerobot-meat-trials report --log=trials.jsonl --table=efforts
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_meat.command_line import Command, CommandError, Subcommands, subcommand
from lerobot_meat.evaluation.trials import (
    TABLES,
    Trial,
    append_trial,
    efforts_markdown,
    read_trials,
    table_markdown,
)
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs
from lerobot_meat.tasks import TASKS, get_task

PROG = "lerobot-meat-trials"
REAL_TASKS = sorted(name for name, spec in TASKS.items() if spec.env_type == "lite6_real")
REPORT_TABLES = [*sorted(TABLES), "efforts"]


def parse_stage(task: str, text: str) -> int:
    """A stage given by name ("put_1") or number."""
    names = get_task(task).stage_names
    if text.isdigit():
        return int(text)
    if text not in names:
        raise ValueError(
            f"--stage must be a number or one of {list(names)} (the stages of {task}), got {text!r}"
        )
    return names.index(text)


@dataclass
class TrialLogConfig:
    """What both subcommands share: the trial log, one JSON line per trial."""

    log: Path  # the trial log (JSON lines): `add` appends to it (creating it), `report` reads it


@dataclass
class AddTrialConfig(TrialLogConfig):
    task: str  # the real task (one of the lite6_* tasks)
    model: str  # the model's name, a row of the table (e.g. MEAT)
    stage: str  # the last stage reached, by name (put_1) or number (0: none)
    seed: int = 0  # the model's training seed: the tables' runs
    efforts: list[int] = field(default_factory=list)  # attempts per object, e.g. '[2,1]'

    def __post_init__(self) -> None:
        if self.task not in REAL_TASKS:
            raise ValueError(f"--task must be one of {REAL_TASKS}, got {self.task!r}")
        self.trial()  # the trial checks its stage and efforts: a bad one is refused before the log is touched

    def trial(self) -> Trial:
        stage = parse_stage(self.task, str(self.stage))
        try:
            return Trial(self.task, self.model, stage, self.seed, self.efforts)
        except ValueError as error:  # "stage must ..." or "efforts must ...": the task is checked above
            raise ValueError(f"--{error}") from error


@dataclass
class ReportConfig(TrialLogConfig):
    table: str  # table4, table5 (the rows per model) or efforts (Fig. 12)
    output_dir: Path | None = None  # also write the table here, as <table>.md

    def __post_init__(self) -> None:
        if self.table not in REPORT_TABLES:
            raise ValueError(f"--table must be one of {REPORT_TABLES}, got {self.table!r}")

    @property
    def output_file(self) -> Path | None:
        return None if self.output_dir is None else Path(self.output_dir) / f"{self.table}.md"


def add_trial(config: AddTrialConfig) -> None:
    trial = config.trial()
    append_trial(config.log, trial)
    print(f"{config.log}: {trial}")


def report(config: ReportConfig) -> None:
    if not Path(config.log).is_file():
        raise CommandError(f"--log={config.log} is not a file")
    try:
        if config.output_file is not None:
            check_outside_inputs(config.output_file, [config.log], "--output_dir")
        trials = read_trials(config.log)
    except (ValueError, OutputConflictError) as error:
        raise CommandError(str(error)) from error
    text = efforts_markdown(trials) if config.table == "efforts" else table_markdown(trials, config.table)
    print(text)
    if config.output_file is not None:
        config.output_file.parent.mkdir(parents=True, exist_ok=True)
        config.output_file.write_text(text)


COMMAND = Subcommands(
    prog=PROG,
    description=__doc__.split("\n")[0].split(": ", 1)[1],
    commands={
        "add": Command(
            prog=subcommand(PROG, "add"),
            config_class=AddTrialConfig,
            run=add_trial,
            description="append one marked trial to the log",
            exit_status="exit status: 0 when the trial is logged, 2 for a bad flag, task, stage or efforts "
            "(one line), 130 on Ctrl-C.",
        ),
        "report": Command(
            prog=subcommand(PROG, "report"),
            config_class=ReportConfig,
            run=report,
            description="print a table from the log (and write it to --output_dir)",
            exit_status="exit status: 0 when the table is printed (and written), 2 for a bad flag, a "
            "missing log, a bad log line, or an --output_dir whose table would be the --log (one line), 130 "
            "on Ctrl-C.",
        ),
    },
    exit_status="exit status: 0 when the trial is logged or the table written, 2 for a bad flag, stage or "
    "log line, or an --output_dir whose table would be the --log (one line), 130 on Ctrl-C.",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
