"""`lerobot-meat-experiment`: run, aggregate or validate an experiment plan.

lerobot-meat-experiment run PLAN [--only 'transfer_cube/meat*/*'] [--skip-failed] [--output-dir DIR]
lerobot-meat-experiment run PLAN --dry-run     # print the commands, run nothing
lerobot-meat-experiment run PLAN --executor ray [--ray-address HOST:PORT] [--gpus-per-run G]
    [--cpus-per-run C] [--max-parallel M] --output-dir /shared/DIR   # every run a Ray task
lerobot-meat-experiment aggregate PLAN         # results.md / results.json from what exists
lerobot-meat-experiment validate PLAN          # check the plan, print its runs and models' flags
lerobot-meat-experiment seeds PLAN             # seeds needed to resolve 5 / 10 pp, from its runs' spread
lerobot-meat-experiment seeds --rates act=0.24,0.16,0.10 --rates meat=0.34,0.24,0.22 --episodes 50
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_meat.experiments.commands import flag_value
from lerobot_meat.experiments.execute import dry_run, execute_plan
from lerobot_meat.experiments.executors import Executor, ExecutorError, LocalExecutor
from lerobot_meat.experiments.flag_fields import check_flag_fields
from lerobot_meat.experiments.plan import Plan, PlanError, load_plan, select_runs
from lerobot_meat.experiments.policy_fields import check_policy_fields
from lerobot_meat.experiments.report import write_results
from lerobot_meat.experiments.sections import EXECUTOR_TYPES
from lerobot_meat.experiments.store import RunStore, error_line

PROG = "lerobot-meat-experiment"
EXIT_CODES = (
    "exit status: 0 when every selected run is done, 1 when any failed (including one failed before and "
    "skipped by --skip-failed; stderr's last line names each with its last error line), 2 for a bad plan "
    "or flag, 130 on Ctrl-C (no unfinished run is marked done)"
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="A resumable experiment harness for MEAT against ACT (paper Tables 1 and 3).",
        epilog=EXIT_CODES,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser(
        "run", help="execute the plan's runs (finished ones are skipped), then aggregate", epilog=EXIT_CODES
    )
    run.add_argument("plan", type=Path)
    run.add_argument("--output-dir", type=Path, default=None, help="default: the plan's output_dir")
    run.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="GLOB",
        help="run ids to execute, e.g. 'transfer_cube/meat*/*'",
    )
    run.add_argument("--dry-run", action="store_true", help="print the commands, execute nothing")
    run.add_argument("--skip-failed", action="store_true", help="do not retry runs that failed before")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument(
        "--executor", choices=EXECUTOR_TYPES, default=None, help="default: the plan's executor.type (local)"
    )
    run.add_argument("--ray-address", default=None, help="HOST:PORT, ray://HOST:PORT, auto")
    run.add_argument("--gpus-per-run", type=float, default=None, help="default: 1 when training on cuda")
    run.add_argument("--cpus-per-run", type=float, default=None, help="default: 1")
    run.add_argument("--max-parallel", type=int, default=None, help="default: as many as the cluster fits")
    aggregate = commands.add_parser("aggregate", help="tables from the runs that exist")
    aggregate.add_argument("plan", type=Path)
    aggregate.add_argument("--output-dir", type=Path, default=None)
    validate = commands.add_parser("validate", help="check a plan and print its runs")
    validate.add_argument("plan", type=Path)
    seeds = commands.add_parser(
        "seeds", help="seeds per model needed to resolve a final-stage difference, from measured spread"
    )
    seeds.add_argument(
        "plan", type=Path, nargs="?", help="take per-seed rates from this plan's finished runs"
    )
    seeds.add_argument("--output-dir", type=Path, default=None)
    seeds.add_argument(
        "--rates", action="append", default=[], metavar="MODEL=R1,R2,...",
        help="per-seed final-stage success rates (fractions) of one model, instead of a plan's",
    )  # fmt: skip
    seeds.add_argument(
        "--compare", action="append", default=[], metavar="MODEL:REFERENCE",
        help="pairs to size (default: the plan's comparisons; with --rates every model against the first)",
    )  # fmt: skip
    seeds.add_argument("--task", default=None, help="the plan's task (default: its first)")
    seeds.add_argument("--episodes", type=int, default=None, help="evaluation episodes per seed")
    seeds.add_argument("--difference", type=float, nargs="+", default=[5.0, 10.0], help="in pp")
    return parser


def print_plan(plan: Plan) -> None:
    runs = plan.runs()
    print(f"plan {plan.name}: {len(runs)} runs ({len(plan.tasks)} tasks x {len(plan.models)} models x "
          f"{len(plan.seeds)} seeds)")  # fmt: skip
    for name, model in plan.models.items():
        flags = " ".join(f"{key}={flag_value(value)}" for key, value in plan.model_flags(name).items())
        print(f"  {name}: --policy.type={model.type} {flags}")


def print_seeds_needed(args: argparse.Namespace, plan: Plan | None) -> int:
    from lerobot_meat.experiments.power import seed_spread, seeds_needed

    pairs: list[tuple[str, str]]
    if args.rates:
        rates = {}
        for item in args.rates:
            name, _, values = item.partition("=")
            try:
                rates[name] = [float(v) for v in values.split(",") if v]
            except ValueError:
                print(f"{PROG}: --rates must be MODEL=R1,R2,... (fractions), got {item!r}", file=sys.stderr)
                return 2
        episodes = args.episodes
        if episodes is None:
            print(f"{PROG}: --rates needs --episodes (evaluation episodes per seed)", file=sys.stderr)
            return 2
        names = list(rates)
        pairs = [(name, names[0]) for name in names[1:]]
    else:
        from lerobot_meat.experiments.aggregate import aggregate_plan
        from lerobot_meat.tasks import TASKS

        task = args.task or plan.tasks[0]
        if task not in plan.tasks:
            print(f"{PROG}: --task {task} is not one of the plan's tasks {plan.tasks}", file=sys.stderr)
            return 2
        results = aggregate_plan(plan, args.output_dir).tasks[task]
        final = next(c for c, stage in TASKS[task].table_columns.items() if stage == TASKS[task].max_stage)
        rates = {m: [r / 100 for r in row.table.columns[final].per_run] for m, row in results.table1.items()}
        sizes = {n for row in results.table1.values() for n in row.table.n_episodes}
        episodes = args.episodes or (sizes.pop() if len(sizes) == 1 else plan.eval.n_episodes)
        pairs = [pair for pair in plan.comparison_pairs() if all(m in rates for m in pair)]
    if args.compare:
        pairs = [tuple(item.split(":", 1)) for item in args.compare]
        unknown = sorted({m for pair in pairs for m in pair} - set(rates))
        if unknown or any(len(pair) != 2 for pair in pairs):
            print(f"{PROG}: --compare pairs must be MODEL:REFERENCE of {sorted(rates)}", file=sys.stderr)
            return 2
    try:
        spreads = {name: seed_spread(name, values, episodes) for name, values in rates.items()}
    except ValueError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2
    print(
        f"| model | seeds | mean | between-seed std (pp) | episode std per seed (pp, {episodes} episodes) |"
    )
    print("|---|---|---|---|---|")
    for s in spreads.values():
        print(f"| {s.model} | {s.n_seeds} | {100 * s.mean:.1f}% | {100 * s.between_seed_var**0.5:.1f} | "
              f"{100 * (s.episode_var / episodes) ** 0.5:.1f} |")  # fmt: skip
    differences = " | ".join(f"{d:g} pp" for d in args.difference)
    print(f"\n| model | reference | {differences} |\n|---|---|" + "---|" * len(args.difference))
    for model, reference in pairs:
        cells = []
        for d in args.difference:
            half = seeds_needed(spreads[model], spreads[reference], d / 100, episodes, power=0.5)
            powered = seeds_needed(spreads[model], spreads[reference], d / 100, episodes, power=0.8)
            cells.append(f"{half} / {powered}")
        print(f"| {model} | {reference} | " + " | ".join(cells) + " |")
    print(f"\nSeeds per model at {episodes} episodes each: 95% interval half-width <= d / 80% power to "
          "resolve a true difference d at 95% (normal approximation).")  # fmt: skip
    return 0


def make_executor(plan: Plan, args: argparse.Namespace) -> Executor:
    """The executor the flags ask for, the plan's `executor:` section filling in what they leave out."""
    spec = plan.executor
    kind = args.executor or spec.type
    ray_flags = {"--ray-address": args.ray_address, "--gpus-per-run": args.gpus_per_run,
                 "--cpus-per-run": args.cpus_per_run, "--max-parallel": args.max_parallel}  # fmt: skip
    if kind != "ray":
        given = [flag for flag, value in ray_flags.items() if value is not None]
        if given:
            raise ExecutorError(f"{', '.join(given)} need --executor ray (or executor.type: ray in the plan)")
        return LocalExecutor(progress=not args.no_progress)
    from lerobot_meat.experiments.executors.ray import RayExecutor, import_ray

    try:
        import_ray()
    except ImportError as error:
        raise ExecutorError(str(error)) from error

    def pick(flag: str, planned):
        return planned if ray_flags[flag] is None else ray_flags[flag]

    return RayExecutor(
        address=pick("--ray-address", spec.ray_address),
        gpus_per_run=pick("--gpus-per-run", spec.gpus_per_run),
        cpus_per_run=pick("--cpus-per-run", spec.cpus_per_run),
        max_parallel=pick("--max-parallel", spec.max_parallel),
        progress=not args.no_progress,
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "seeds" and args.plan is None:
        if not args.rates:
            print(f"{PROG}: seeds needs a PLAN or --rates", file=sys.stderr)
            return 2
        return print_seeds_needed(args, None)
    try:
        plan = load_plan(args.plan)
        if args.command in ("validate", "run"):
            check_policy_fields(plan)
            check_flag_fields(plan)
    except (PlanError, OSError) as error:
        print(f"{PROG}: invalid plan {args.plan}: {error}", file=sys.stderr)
        return 2
    if args.command == "validate":
        print_plan(plan)
        return 0
    if args.command == "seeds":
        return print_seeds_needed(args, plan)
    store = RunStore(Path(args.output_dir or plan.output_dir))
    if args.command == "run":
        if args.dry_run:
            dry_run(plan, store, select_runs(plan.runs(), args.only))
            return 0
        try:
            executor = make_executor(plan, args)  # a missing extra or a bad setting fails here
            statuses = execute_plan(
                plan, store.root, only=args.only, retry_failed=not args.skip_failed, executor=executor
            )
        except ExecutorError as error:
            print(f"{PROG}: {error}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted; no unfinished run is marked done, the same command finishes the "
                  f"plan", file=sys.stderr)  # fmt: skip
            return 130
        done = sum(status.done for status in statuses.values())
        skipped = sum(status.skipped for status in statuses.values())
        print(f"{len(statuses)} runs: {done} done ({skipped} skipped as finished or failed before), "
              f"{len(statuses) - done} failed")  # fmt: skip
        failed = [status for status in statuses.values() if not status.done]
    else:
        failed = []
    write_results(plan, store.root)
    print(store.results_md.read_text())
    print(f"written: {store.results_md}, {store.results_json}")
    if failed:
        # Last, on stderr: what a shell chain or a CI log shows of a run that did not finish.
        reasons = "; ".join(f"{status.run} ({error_line(status.error) or 'no error recorded'})"
                            for status in failed)  # fmt: skip
        print(f"{PROG}: {len(failed)} of {len(statuses)} runs failed: {reasons}", file=sys.stderr)
        return 1
    return 0
