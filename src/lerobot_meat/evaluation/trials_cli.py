"""`lerobot-meat-trials`: mark real Lite 6 trials as they run, then print the paper's Table 4 / 5 and Fig. 12.

lerobot-meat-trials add --log trials.jsonl --task lite6_chopsticks --model MEAT --stage put_1 --efforts 2,1
lerobot-meat-trials report --log trials.jsonl --table table4
lerobot-meat-trials report --log trials.jsonl --table efforts
"""

import argparse
import sys
from pathlib import Path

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

REAL_TASKS = sorted(name for name, spec in TASKS.items() if spec.env_type == "lite6_real")


def parse_stage(task: str, text: str) -> int:
    """A stage given by name ("put_1") or number."""
    names = get_task(task).stage_names
    if text.isdigit():
        return int(text)
    if text not in names:
        raise ValueError(f"--stage must be a number or one of {list(names)} for {task}, got {text!r}")
    return names.index(text)


def build_parser() -> argparse.ArgumentParser:
    """The command's subcommands and flags; the docs' commands are parsed with it."""
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-trials",
        description=__doc__.split("\n")[0],
        epilog="exit status: 0 when the trial is logged or the table written, 2 for a bad flag, stage or log "
        "line, or an --output that is the --log (one line), 130 on Ctrl-C.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    add = commands.add_parser("add", help="append one marked trial to the log")
    add.add_argument("--log", type=Path, required=True)
    add.add_argument("--task", required=True, choices=REAL_TASKS)
    add.add_argument("--model", required=True)
    add.add_argument("--seed", type=int, default=0)
    add.add_argument("--stage", required=True, help="the last stage reached, by name or number (0: none)")
    add.add_argument("--efforts", default="", help="attempts per object, comma-separated (e.g. 2,1)")
    report = commands.add_parser("report", help="print a table from the log")
    report.add_argument("--log", type=Path, required=True)
    report.add_argument("--table", required=True, choices=[*sorted(TABLES), "efforts"])
    report.add_argument("--output", type=Path, default=None, help="also write the table here")
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        _trials(argv)
    except KeyboardInterrupt:
        print("lerobot-meat-trials: interrupted", file=sys.stderr)
        return 130
    return 0


def _trials(argv: list[str] | None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "add":
            efforts = [int(v) for v in args.efforts.split(",") if v.strip()]
            trial = Trial(args.task, args.model, parse_stage(args.task, args.stage), args.seed, efforts)
            append_trial(args.log, trial)
            print(f"{args.log}: {trial}")
            return
        if not args.log.is_file():
            parser.error(f"--log {args.log} is not a file")
        if args.output is not None:
            check_outside_inputs(args.output, [args.log], "--output")
        trials = read_trials(args.log)
        text = efforts_markdown(trials) if args.table == "efforts" else table_markdown(trials, args.table)
    except (ValueError, OutputConflictError) as error:
        parser.error(str(error))
    print(text)
    if args.output:
        args.output.write_text(text)


if __name__ == "__main__":
    sys.exit(main())
