"""`results.md` and `results.json`: the aggregated records rendered for a person and for tools."""

from __future__ import annotations

from pathlib import Path

from lerobot_meat.experiments.aggregate import (
    BOOTSTRAP_SAMPLES,
    Results,
    aggregate_plan,
    collect_chunk_errors,
)
from lerobot_meat.experiments.plan import Plan
from lerobot_meat.experiments.store import RunStore, error_line, write_json, write_text_atomically
from lerobot_meat.tasks import TASKS


def _pm(mean: float | None, std: float | None, n: int, spec: str = "{:.1f}") -> str:
    if mean is None:
        return "n/a"
    return spec.format(mean) + (f" ± {spec.format(std)}" if n > 1 and std is not None else "")


def _table1(task: str, results: Results) -> list[str]:
    columns = list(TASKS[results.stage_task(task)].table_columns)
    title = (
        f"{task}: its tasks' episodes pooled (the mean over its tasks)" if task in results.pooled else task
    )
    lines = [f"## {title}\n\n### Table 1: stage-wise success (%)\n"]
    lines.append("| model | " + " | ".join(columns) + " | seeds | episodes/seed |")
    lines.append("|---|" + "---|" * (len(columns) + 2))
    for model, row in results.tasks[task].table1.items():
        table = row.table
        cells = [_pm(table.columns[c].mean, table.columns[c].std, table.n_runs) for c in columns]
        episodes = "/".join(str(n) for n in sorted(set(table.n_episodes)))
        lines.append(f"| {model} | " + " | ".join(cells) + f" | {table.n_runs} | {episodes} |")
    lines.append("\nMean ± sample std over training seeds; every model is evaluated on the same episodes.\n")
    return lines


def _table2(task: str, results: Results) -> list[str]:
    table2 = results.tasks[task].table2
    if not table2:
        return []
    over = next(iter(table2.values())).over
    lines = [
        "### Table 2: success (%), highest | average\n",
        "| model | highest | average | seeds | checkpoints |",
    ]
    lines.append("|---|---|---|---|---|")
    for model, row in table2.items():
        steps = ", ".join(str(step) for step in row.steps)
        lines.append(f"| {model} | {row.highest:.1f} | {row.average:.1f} | {len(row.seeds)} | {steps} |")
    if over == "seeds":
        how = (
            "highest = the best seed's success at the final checkpoint, average = the mean over seeds of the "
            "final checkpoint's success"
        )
    else:
        how = (
            "per seed, the best and the mean success over its evaluated checkpoints; highest = the mean over "
            "seeds of each seed's best, average = the mean over seeds of each seed's mean"
        )
    return lines + [f"\nFinal-stage success; {how}.\n"]


def _table3(task: str, results: Results) -> list[str]:
    # routing draws with matplotlib; imported here so that reading a plan does not load it.
    from lerobot_meat.routing.tables import TABLE3_COLUMNS

    table3 = results.tasks[task].table3
    if not table3:
        return []
    lines = ["### Table 3: routing (dataset replay)\n"]
    lines.append("| model | " + " | ".join(name for name, _, _ in TABLE3_COLUMNS) + " | seeds |")
    lines.append("|---|" + "---|" * (len(TABLE3_COLUMNS) + 1))
    for model, row in table3.items():
        n = len(row.seeds)
        cells = []
        for _, key, spec in TABLE3_COLUMNS:
            figure = row.figures[key]
            if spec == "pct":
                mean = None if figure.mean is None else 100 * figure.mean
                std = None if figure.std is None else 100 * figure.std
                cells.append(_pm(mean, std, n) + ("%" if mean is not None else ""))
            else:
                cells.append(_pm(figure.mean, figure.std, n, spec))
        lines.append(f"| {model} | " + " | ".join(cells) + f" | {n} |")
    return lines + [""]


def _differences(task: str, results: Results) -> list[str]:
    differences = results.tasks[task].differences
    if not differences:
        return []
    lines = [f"### Final-stage (reward {TASKS[results.stage_task(task)].max_stage}) success: differences\n"]
    lines.append("| model | reference | difference (pp) | 95% bootstrap CI (pp) | seeds | episodes |")
    lines.append("|---|---|---|---|---|---|")
    for d in differences:
        i = d.interval
        lines.append(
            f"| {d.model} | {d.reference} | {i.difference_pp:+.1f} | "
            f"[{i.ci_low_pp:+.1f}, {i.ci_high_pp:+.1f}] | "
            f"{i.n_seeds[0]} vs {i.n_seeds[1]} | {i.n_episodes[0]} vs {i.n_episodes[1]} |"
        )
    first = differences[0].interval
    lines.append(
        f"\nPercentile bootstrap ({first.n_boot} replicates, numpy RNG seed {first.rng_seed}) resampling "
        "seeds, then episodes within seeds.\n"
    )
    return lines


def _chunk_error(task: str, results: Results) -> list[str]:
    from lerobot_meat.evaluation.chunk_error_report import to_markdown

    table, missing = results.tasks[task].chunk_error, results.tasks[task].chunk_error_missing
    lines = []
    if table is not None:
        lines += [
            "### Held-out chunk error by position (lerobot-meat-chunk-error)\n",
            to_markdown(table.models, table.differences),
            f"![chunk error by position](chunk_error_{task}.png)\n",
        ]
    if missing:
        lines.append(
            f"Done runs without a chunk-error file (finished before the stage was enabled; delete their "
            f"status.json to run it): {', '.join(missing)}\n"
        )
    return lines


def results_markdown(results: Results, title: str = "") -> str:
    """Table 1, Table 3 and the differences for every task, then failed and pending runs and datasets."""
    lines = [f"# {title}\n" if title else ""]
    for task in results.tasks:
        lines += _table1(task, results) + _table2(task, results) + _table3(task, results)
        lines += _differences(task, results) + _chunk_error(task, results)
    if results.failed:
        lines.append("## Failed runs (excluded from every table)\n")
        lines.append("| run | stage | error |\n|---|---|---|")
        for status in results.failed:
            error = error_line(status.error)[:300].replace("|", "\\|")
            lines.append(f"| {status.run} | {status.failed_stage or ''} | {error} |")
        lines.append("")
    if results.pending:
        lines.append(f"## Not run yet ({len(results.pending)})\n")
        lines.append(", ".join(results.pending) + "\n")
    text = "\n".join(lines)
    for task, status in results.datasets.items():
        if status.n_saved is None:  # a converted dataset: no scripted summary
            text += f"\nDataset {task}: {status.status} (converted).\n"
            continue
        text += (
            f"\nDataset {task}: {status.status}, {status.n_saved} episodes saved, "
            f"{status.n_success}/{status.n_episodes} scripted successes.\n"
        )
    return text


def write_results(
    plan: Plan, output_dir: Path | str | None = None, n_boot: int = BOOTSTRAP_SAMPLES
) -> Results:
    """Aggregate what exists and write `<output_dir>/results.{json,md}`; returns the results."""
    store = RunStore(Path(output_dir or plan.output_dir))
    results = aggregate_plan(plan, store.root, n_boot)
    store.root.mkdir(parents=True, exist_ok=True)
    write_json(store.results_json, results.to_dict())
    write_text_atomically(store.results_md, results_markdown(results, f"Experiment {plan.name}"))
    for task, models in collect_chunk_errors(plan, store).items():
        from lerobot_meat.evaluation.chunk_error_report import plot_error_by_position

        plot_error_by_position(models, store.root / f"chunk_error_{task}.png", title=f"{plan.name}: {task}")
    return results
