"""One model pair's differences across plans, by the number of tasks each result pools.

A task-count sweep spans plans (one task, four, ten: each a plan with its own store). For each plan task, this
collects `model - reference` in held-out chunk error and in final-stage success, both with the intervals
`aggregate` computes, so the sweep reads as one table and one figure (difference against task count).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from lerobot_meat.evaluation.chunk_error_report import REGIONS, ErrorDifference
from lerobot_meat.experiments.aggregate import BOOTSTRAP_SAMPLES, BootstrapInterval, aggregate_plan
from lerobot_meat.experiments.plan import Plan


@dataclass(frozen=True)
class ComparedTask:
    """`model - reference` on one plan task; None where either model has no finished run with that result."""

    plan: str
    task: str  # the plan task: a registry task or a task group
    n_tasks: int  # registry tasks it pools
    chunk_error: ErrorDifference | None
    success: BootstrapInterval | None  # final stage, percentage points


def compare_plans(
    plans: Sequence[tuple[Plan, Path]],
    model: str,
    reference: str,
    region: str = "all",
    n_boot: int = BOOTSTRAP_SAMPLES,
) -> list[ComparedTask]:
    """`model - reference` on every task of every (plan, run store), ordered by the number of tasks pooled.

    Raises:
        ValueError: `region` is not a chunk region, `model` is `reference`, or a plan lacks either model or
            does not compare them.
    """
    if region not in REGIONS:
        raise ValueError(f"region must be one of {list(REGIONS)}, got {region!r}")
    if model == reference:
        raise ValueError(f"model and reference are both {model!r}: compare two models")
    compared = []
    for plan, store in plans:
        missing = [name for name in (model, reference) if name not in plan.models]
        if missing:
            raise ValueError(f"plan {plan.name} has no model {missing}: its models are {list(plan.models)}")
        if (model, reference) not in plan.comparison_pairs():
            # `aggregate` computes the plan's comparisons only (each model against the baseline, then its
            # `comparisons`), and this reads what it computed
            raise ValueError(
                f"plan {plan.name} does not compare {model} with {reference}: its comparisons are "
                f"{plan.comparison_pairs()} (add the pair to its `comparisons`)"
            )
        results = aggregate_plan(plan, store, n_boot)
        for task in plan.tasks:
            found = results.tasks.get(task)
            chunk = success = None
            if found is not None:
                success = next(
                    (d.interval for d in found.differences if (d.model, d.reference) == (model, reference)),
                    None,
                )
                if found.chunk_error is not None:
                    chunk = next(
                        (d for d in found.chunk_error.differences
                         if (d.model, d.reference, d.region) == (model, reference, region)),
                        None,
                    )  # fmt: skip
            compared.append(ComparedTask(plan.name, task, len(plan.members(task)), chunk, success))
    return sorted(compared, key=lambda c: c.n_tasks)


def _interval(value: float, low: float, high: float, spec: str) -> str:
    return f"{value:{spec}} [{low:{spec}}, {high:{spec}}]"


def comparison_markdown(compared: Sequence[ComparedTask], model: str, reference: str, region: str) -> str:
    """A table: one row per plan task, both differences with their 95% intervals and seed counts."""
    lines = [
        f"| tasks | plan | task | {model} - {reference}: chunk error ({region}) | seeds | "
        f"{model} - {reference}: success (pp) | seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in compared:
        chunk = seeds_chunk = success = seeds_success = "-"
        if c.chunk_error is not None:
            e = c.chunk_error
            chunk = _interval(e.difference, e.ci_low, e.ci_high, "+.4f")
            seeds_chunk = f"{e.n_seeds[0]} vs {e.n_seeds[1]}"
        if c.success is not None:
            s = c.success
            success = _interval(s.difference_pp, s.ci_low_pp, s.ci_high_pp, "+.1f")
            seeds_success = f"{s.n_seeds[0]} vs {s.n_seeds[1]}"
        lines.append(
            f"| {c.n_tasks} | {c.plan} | {c.task} | {chunk} | {seeds_chunk} | {success} | {seeds_success} |"
        )
    return "\n".join(lines) + "\n"


def _seeds_label(n_seeds: Sequence[int]) -> str:
    return f"{n_seeds[0]} vs {n_seeds[1]} seed" + ("" if tuple(n_seeds) == (1, 1) else "s")


def plot_comparison(
    compared: Sequence[ComparedTask], model: str, reference: str, region: str, path: Path
) -> Path:
    """Both differences against the number of tasks, each with its 95% interval and its seed counts
    (`model` vs `reference`), zero marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_chunk, ax_success) = plt.subplots(1, 2, figsize=(9, 3.4))
    panels = (
        (ax_chunk, [(c.n_tasks, c.chunk_error) for c in compared if c.chunk_error is not None],
         lambda d: (d.difference, d.ci_low, d.ci_high), f"held-out chunk error ({region}), L1"),
        (ax_success, [(c.n_tasks, c.success) for c in compared if c.success is not None],
         lambda d: (d.difference_pp, d.ci_low_pp, d.ci_high_pp), "final-stage success (pp)"),
    )  # fmt: skip
    for ax, points, values, label in panels:
        ax.axhline(0.0, color="grey", linewidth=0.8)
        if points:
            xs = [n for n, _ in points]
            mid, low, high = zip(*(values(d) for _, d in points), strict=True)
            errors = [[m - lo for m, lo in zip(mid, low, strict=True)],
                      [hi - m for m, hi in zip(mid, high, strict=True)]]  # fmt: skip
            ax.errorbar(xs, mid, yerr=errors, fmt="o-", capsize=4)
            for x, m, (_, d) in zip(xs, mid, points, strict=True):
                right = x == max(xs)  # the last point's label to its left, inside the axes
                ax.annotate(_seeds_label(d.n_seeds), (x, m), textcoords="offset points",
                            xytext=(-6 if right else 6, 6), ha="right" if right else "left", fontsize=7,
                            color="dimgrey")  # fmt: skip
            ax.set_xticks(sorted(set(xs)))
        ax.set_xlabel("tasks in the training data")
        ax.set_title(f"{model} - {reference}: {label}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
