"""`lerobot-meat-stages`: the paper's stage-wise success table from `lerobot-eval` outputs."""

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from lerobot_meat.evaluation.stage_success import (
    aggregate_runs,
    max_rewards_from_eval_info,
    subtask_rates,
    to_markdown,
)
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs
from lerobot_meat.tasks import TASKS


def build_parser() -> argparse.ArgumentParser:
    """The command's flags; the docs' commands are parsed with it."""
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-stages",
        description="Stage-wise success (Table 1) from eval_info.json files.",
        epilog="exit status: 0 when the table is printed (and written), 2 for a bad flag, a missing or "
        "malformed file, or an --output that is one of the inputs (one line), 130 on Ctrl-C.",
    )
    parser.add_argument("eval_info", nargs="+", type=Path, help="eval_info.json files, one per run / seed")
    parser.add_argument("--task", required=True, choices=sorted(TASKS))
    parser.add_argument("--format", choices=["markdown", "json"], default="markdown")
    parser.add_argument("--label", default="model", help="row label in the Markdown table")
    parser.add_argument("--output", type=Path, default=None, help="also write the result here")
    parser.add_argument(
        "--subtask-log",
        type=Path,
        default=None,
        help="franka_kitchen: the env's --env.subtask_log file, for per-subtask completion rates",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        _table(argv)
    except KeyboardInterrupt:
        print("lerobot-meat-stages: interrupted", file=sys.stderr)
        return 130
    return 0


def _table(argv: list[str] | None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    missing = [str(path) for path in args.eval_info if not path.is_file()]
    if missing:
        parser.error(f"eval_info file(s) not found: {missing}")
    if args.subtask_log is not None and not args.subtask_log.is_file():
        parser.error(f"--subtask-log: no file {args.subtask_log}")
    if args.output is not None:
        try:
            check_outside_inputs(args.output, [*args.eval_info, args.subtask_log], "--output")
        except OutputConflictError as error:
            parser.error(str(error))
    try:
        table = aggregate_runs([max_rewards_from_eval_info(path) for path in args.eval_info], args.task)
        subtasks = subtask_rates(args.subtask_log) if args.subtask_log else None
    except ValueError as error:
        parser.error(str(error))
    if args.format == "markdown":
        text = to_markdown(table, args.label) + ("\n" + subtasks.to_markdown() if subtasks else "")
    else:
        text = json.dumps(
            {**table.to_dict(), **({"subtasks": asdict(subtasks)} if subtasks else {})}, indent=2
        )
    print(text)
    if args.output:
        args.output.write_text(text)


if __name__ == "__main__":
    sys.exit(main())
