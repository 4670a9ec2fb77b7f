"""`lerobot-meat-experiment`: run, aggregate or validate an experiment plan.

    lerobot-meat-experiment run --plan=PLAN [--only='[transfer_cube/meat*/*]'] [--skip_failed=true] \\
        [--output_dir=DIR]
    lerobot-meat-experiment run --plan=PLAN --dry_run=true     # print the commands, run nothing
    lerobot-meat-experiment run --plan=PLAN --executor.type=ray [--executor.ray_address=HOST:PORT] \\
        [--executor.gpus_per_run=G] [--executor.cpus_per_run=C] [--executor.max_parallel=M] \\
        --output_dir=/shared/DIR                                # every run a Ray task
    lerobot-meat-experiment aggregate --plan=PLAN   # results.md / results.json from what exists
    lerobot-meat-experiment validate --plan=PLAN    # check the plan, print its runs and models' flags
    lerobot-meat-experiment seeds --plan=PLAN       # seeds needed to resolve 5 / 10 pp, from its runs' spread
    lerobot-meat-experiment seeds --rates='{act: [0.24, 0.16, 0.10], meat: [0.34, 0.24, 0.22]}' --episodes=50
    lerobot-meat-experiment compare --plans='[PLAN_A, PLAN_B]' [--stores='[DIR_A, DIR_B]'] \\
        [--model=meat] [--reference=dense_act] [--figure=sweep.png]   # one pair's differences by task count
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

from lerobot_meat.command_line import Command, CommandError, Subcommands, subcommand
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
    "skipped by --skip_failed=true; stderr's last line names each with its last error line), 2 for a bad "
    "plan or flag (one line), 130 on Ctrl-C (no unfinished run is marked done)"
)
DONE_OR_BAD = "exit status: 0 when done, 2 for a bad plan or flag (one line), 130 on Ctrl-C"


# --- the configs: what the subcommands share is one base class each ----------------------------------------
@dataclass
class PlanConfig:
    plan: Path  # the experiment plan, a YAML or JSON file


@dataclass
class StoreConfig(PlanConfig):
    output_dir: Path | None = None  # the run store; default: the plan's output_dir


@dataclass
class ExecutorConfig:
    """`--executor.*`: the plan's `executor:` section, field for field; a flag given overrides its value."""

    type: str | None = None  # local or ray; default: the plan's (local)
    ray_address: str | None = None  # HOST:PORT, ray://HOST:PORT, auto
    gpus_per_run: float | None = None  # default: the plan's, else 1 when training on cuda
    cpus_per_run: float | None = None  # default: the plan's, else 1
    max_parallel: int | None = None  # default: the plan's, else as many as the cluster fits

    def __post_init__(self) -> None:
        if self.type is not None and self.type not in EXECUTOR_TYPES:
            raise ValueError(f"--executor.type must be one of {list(EXECUTOR_TYPES)}, got {self.type!r}")
        if self.gpus_per_run is not None and self.gpus_per_run < 0:
            raise ValueError(f"--executor.gpus_per_run must be >= 0, got {self.gpus_per_run}")
        if self.cpus_per_run is not None and self.cpus_per_run <= 0:
            raise ValueError(f"--executor.cpus_per_run must be > 0, got {self.cpus_per_run}")
        if self.max_parallel is not None and self.max_parallel < 1:
            raise ValueError(f"--executor.max_parallel must be >= 1, got {self.max_parallel}")

    def given(self) -> dict[str, object]:
        """The Ray settings given as flags (type aside), by field name."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "type" and getattr(self, f.name) is not None}  # fmt: skip


@dataclass
class RunConfig(StoreConfig):
    only: list[str] | None = None  # run ids to execute, globs: '[transfer_cube/meat*/*]'
    dry_run: bool = False  # print the commands, execute nothing
    skip_failed: bool = False  # do not retry runs that failed before
    progress: bool = True  # a progress bar over the runs
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)


@dataclass
class SeedsConfig(StoreConfig):
    plan: Path | None = None  # take per-seed rates from this plan's finished runs
    # per-seed final-stage success rates (fractions) per model, instead of a plan's: '{act: [0.24, 0.16]}'
    rates: dict[str, list[float]] = field(default_factory=dict)
    # [model, reference] pairs to size; default: the plan's comparisons, with --rates each against the first
    compare: list[tuple[str, str]] = field(default_factory=list)
    # one of the plan's results keys (a task, a group, <group>/<task>); default: its first task
    task: str | None = None
    episodes: int | None = None  # evaluation episodes per seed; default: the plan's
    difference: list[float] = field(default_factory=lambda: [5.0, 10.0])  # true differences to resolve, pp

    def __post_init__(self) -> None:
        if (self.plan is None) == (not self.rates):
            raise ValueError("seeds needs --plan or --rates (one of them)")
        if self.rates and self.episodes is None:
            raise ValueError("--rates needs --episodes (evaluation episodes per seed)")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {self.episodes}")
        if not self.difference or any(d <= 0 for d in self.difference):
            raise ValueError(f"--difference must be a non-empty list of positive pp, got {self.difference}")


@dataclass
class CompareConfig:
    plans: list[Path] = field(default_factory=list)  # the plans to compare, each with its own run store
    stores: list[Path] = field(default_factory=list)  # each plan's store, in order; default: its own
    model: str = "meat"
    reference: str | None = None  # default: the first plan's baseline
    region: str = "all"  # the chunk region compared: near, middle, distal or all
    figure: Path | None = None  # also draw both differences against the task count here (PNG)

    def __post_init__(self) -> None:
        if not self.plans:
            raise ValueError("compare needs --plans='[PLAN, ...]' (one or more plan files)")
        if self.stores and len(self.stores) != len(self.plans):
            raise ValueError(f"--stores needs one store per plan ({len(self.plans)}), got {len(self.stores)}")


# --- the subcommands ----------------------------------------------------------------------------------------
def read_plan(config: PlanConfig, check_fields: bool = False) -> Plan:
    """The plan, with its models' `--policy.*` and the commands' flags checked when it is to run."""
    try:
        plan = load_plan(config.plan)
        if check_fields:
            check_policy_fields(plan)
            check_flag_fields(plan)
    except (PlanError, OSError) as error:
        raise CommandError(f"invalid plan {config.plan}: {error}") from error
    return plan


def validate(config: PlanConfig) -> None:
    plan = read_plan(config, check_fields=True)
    runs = plan.runs()
    print(f"plan {plan.name}: {len(runs)} runs ({len(plan.tasks)} tasks x {len(plan.models)} models x "
          f"{len(plan.seeds)} seeds)")  # fmt: skip
    for name, model in plan.models.items():
        flags = " ".join(f"{key}={flag_value(value)}" for key, value in plan.model_flags(name).items())
        print(f"  {name}: --policy.type={model.type} {flags}")


def make_executor(plan: Plan, config: RunConfig) -> Executor:
    """The executor the flags ask for, the plan's `executor:` section filling in what they leave out."""
    spec, flags = plan.executor, config.executor
    given = flags.given()
    if (flags.type or spec.type) != "ray":
        if given:
            named = ", ".join(f"--executor.{name}" for name in given)
            raise ExecutorError(f"{named} need --executor.type=ray (or executor.type: ray in the plan)")
        return LocalExecutor(progress=config.progress)
    from lerobot_meat.experiments.executors.ray import RayExecutor, import_ray

    try:
        import_ray()
    except ImportError as error:
        raise ExecutorError(str(error)) from error
    settings = {f.name: given.get(f.name, getattr(spec, f.name)) for f in fields(flags) if f.name != "type"}
    return RayExecutor(address=settings.pop("ray_address"), progress=config.progress, **settings)


def run(config: RunConfig) -> int:
    plan = read_plan(config, check_fields=True)
    store = RunStore(Path(config.output_dir or plan.output_dir))
    if config.dry_run:
        dry_run(plan, store, select_runs(plan.runs(), config.only))
        return 0
    try:
        executor = make_executor(plan, config)  # a missing extra or a bad setting fails here
        statuses = execute_plan(
            plan, store.root, only=config.only, retry_failed=not config.skip_failed, executor=executor
        )
    except ExecutorError as error:
        raise CommandError(str(error)) from error
    done = sum(status.done for status in statuses.values())
    skipped = sum(status.skipped for status in statuses.values())
    print(f"{len(statuses)} runs: {done} done ({skipped} skipped as finished or failed before), "
          f"{len(statuses) - done} failed")  # fmt: skip
    failed = [status for status in statuses.values() if not status.done]
    print_results(plan, store)
    if failed:
        # Last, on stderr: what a shell chain or a CI log shows of a run that did not finish.
        reasons = "; ".join(f"{status.run} ({error_line(status.error) or 'no error recorded'})"
                            for status in failed)  # fmt: skip
        print(f"{RUN.prog}: {len(failed)} of {len(statuses)} runs failed: {reasons}", file=sys.stderr)
        return 1
    return 0


def print_results(plan: Plan, store: RunStore) -> None:
    write_results(plan, store.root)
    print(store.results_md.read_text())
    print(f"written: {store.results_md}, {store.results_json}")


def aggregate(config: StoreConfig) -> None:
    plan = read_plan(config)
    print_results(plan, RunStore(Path(config.output_dir or plan.output_dir)))


def plan_rates(config: SeedsConfig) -> tuple[dict[str, list[float]], int, list[tuple[str, str]]]:
    """Per-seed final-stage rates (fractions) of the plan's finished runs, the episodes per seed, and the
    plan's comparisons among the models that have rates."""
    from lerobot_meat.experiments.aggregate import aggregate_plan

    plan = read_plan(config)
    task = config.task or plan.tasks[0]
    known = plan.result_keys()  # a task group's tasks too, as <group>/<task>
    if task not in known:
        raise CommandError(f"--task={task} is not one of the plan's results {known}")
    results = aggregate_plan(plan, config.output_dir).tasks[task]
    spec = plan.task_spec(task)
    final = next(c for c, stage in spec.table_columns.items() if stage == spec.max_stage)
    rates = {m: [r / 100 for r in row.table.columns[final].per_run] for m, row in results.table1.items()}
    sizes = {n for row in results.table1.values() for n in row.table.n_episodes}
    episodes = config.episodes or (sizes.pop() if len(sizes) == 1 else plan.eval.n_episodes)
    return rates, episodes, [pair for pair in plan.comparison_pairs() if all(m in rates for m in pair)]


def seeds(config: SeedsConfig) -> None:
    from lerobot_meat.experiments.power import seed_spread, seeds_needed

    if config.rates:
        rates, episodes = config.rates, config.episodes
        names = list(rates)
        pairs = [(name, names[0]) for name in names[1:]]
    else:
        rates, episodes, pairs = plan_rates(config)
    if config.compare:
        pairs = [tuple(pair) for pair in config.compare]
        unknown = sorted({m for pair in pairs for m in pair} - set(rates))
        if unknown:
            raise CommandError(f"--compare names {unknown}, which have no rates: pairs of {sorted(rates)}")
        sized = list(dict.fromkeys(m for pair in pairs for m in pair))
    else:  # the default comparisons: those whose models have a spread to measure yet
        single = sorted(m for m, values in rates.items() if len(values) < 2)
        if single:
            print(f"left out until they have 2 seeds: {single}", file=sys.stderr)
        sized = [m for m in rates if m not in single]
        if not sized:
            raise CommandError(f"no model has 2 seeds yet, so no spread to measure: {sorted(rates)}")
        pairs = [pair for pair in pairs if not set(pair) & set(single)]
    try:
        spreads = {name: seed_spread(name, rates[name], episodes) for name in sized}
    except ValueError as error:
        raise CommandError(str(error)) from error
    print(
        f"| model | seeds | mean | between-seed std (pp) | episode std per seed (pp, {episodes} episodes) |"
    )
    print("|---|---|---|---|---|")
    for s in spreads.values():
        print(f"| {s.model} | {s.n_seeds} | {100 * s.mean:.1f}% | {100 * s.between_seed_var**0.5:.1f} | "
              f"{100 * (s.episode_var / episodes) ** 0.5:.1f} |")  # fmt: skip
    differences = " | ".join(f"{d:g} pp" for d in config.difference)
    print(f"\n| model | reference | {differences} |\n|---|---|" + "---|" * len(config.difference))
    for model, reference in pairs:
        cells = []
        for d in config.difference:
            half = seeds_needed(spreads[model], spreads[reference], d / 100, episodes, power=0.5)
            powered = seeds_needed(spreads[model], spreads[reference], d / 100, episodes, power=0.8)
            cells.append(f"{half} / {powered}")
        print(f"| {model} | {reference} | " + " | ".join(cells) + " |")
    print(f"\nSeeds per model at {episodes} episodes each: 95% interval half-width <= d / 80% power to "
          "resolve a true difference d at 95% (normal approximation).")  # fmt: skip


def compare(config: CompareConfig) -> None:
    from lerobot_meat.experiments.compare import compare_plans, comparison_markdown, plot_comparison

    plans = [read_plan(PlanConfig(path)) for path in config.plans]
    stores = config.stores or [Path(plan.output_dir) for plan in plans]
    reference = config.reference or plans[0].baseline
    if not reference:
        raise CommandError(f"--reference is needed: plan {plans[0].name} names no baseline")
    try:
        pairs = list(zip(plans, stores, strict=True))
        compared = compare_plans(pairs, config.model, reference, config.region)
    except ValueError as error:
        raise CommandError(str(error)) from error
    print(comparison_markdown(compared, config.model, reference, config.region))
    if config.figure is not None:
        print(f"written: {plot_comparison(compared, config.model, reference, config.region, config.figure)}")


RUN = Command(
    prog=subcommand(PROG, "run"),
    config_class=RunConfig,
    run=run,
    description="Execute the plan's runs (finished ones are skipped), then aggregate.",
    exit_status=EXIT_CODES,
    interrupted="interrupted; no unfinished run is marked done, the same command finishes the plan",
)
COMMAND = Subcommands(
    prog=PROG,
    description="A resumable experiment harness for MEAT against ACT (paper Tables 1 and 3).",
    commands={
        "run": RUN,
        "aggregate": Command(
            prog=subcommand(PROG, "aggregate"),
            config_class=StoreConfig,
            run=aggregate,
            description="Tables (results.md, results.json) from the runs that exist.",
            exit_status=DONE_OR_BAD,
        ),
        "validate": Command(
            prog=subcommand(PROG, "validate"),
            config_class=PlanConfig,
            run=validate,
            description="Check a plan and print its runs and its models' flags.",
            exit_status=DONE_OR_BAD,
        ),
        "seeds": Command(
            prog=subcommand(PROG, "seeds"),
            config_class=SeedsConfig,
            run=seeds,
            description="Seeds per model needed to resolve a final-stage difference, from measured spread.",
            exit_status=DONE_OR_BAD,
        ),
        "compare": Command(
            prog=subcommand(PROG, "compare"),
            config_class=CompareConfig,
            run=compare,
            description="One model pair's differences across plans (a task-count sweep): a table, a figure.",
            exit_status=DONE_OR_BAD,
        ),
    },
    exit_status=EXIT_CODES,
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
