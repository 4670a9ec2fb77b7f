"""Stage-wise success (the paper's Table 1) from `lerobot-eval`'s `eval_info.json` (`lerobot-meat-stages`).

ALOHA's rewards are stages: Transfer Cube 1 touch, 2 lift, 3 attempted transfer, 4 transfer; Insertion 1 touch
both, 2 grasp both, 3 peg touches socket, 4 inserted. The rate of stage k is the share of episodes whose
maximum reward reached k. Several runs (seeds) are aggregated as mean and sample standard deviation.
"""

import argparse
import json
from pathlib import Path

import numpy as np

# Table 1's columns: name -> reward stage.
TABLE_1_COLUMNS = {
    "transfer_cube": {"Touch": 1, "Lift": 2, "Transfer": 4},
    "insertion": {"Grasp": 2, "Contact": 3, "Insert": 4},
}
MAX_STAGE = 4


def stage_rates(max_rewards, max_stage: int = MAX_STAGE) -> dict[int, float]:
    """{k: share of episodes whose max reward >= k} for k = 1..max_stage, from per-episode max rewards."""
    rewards = np.asarray(max_rewards, dtype=float)
    if rewards.size == 0:
        raise ValueError("no episodes: max_rewards is empty")
    return {k: float((rewards >= k).mean()) for k in range(1, max_stage + 1)}


def max_rewards_from_eval_info(path: Path) -> list[float]:
    """Per-episode max rewards of every task in one `eval_info.json`."""
    info = json.loads(Path(path).read_text())
    if "per_task" not in info:
        raise ValueError(f"{path} has no 'per_task' entry; is it lerobot-eval's eval_info.json?")
    return [reward for task in info["per_task"] for reward in task["metrics"]["max_rewards"]]


def aggregate_runs(runs: list[list[float]], task: str) -> dict:
    """Table 1 rates per run, then mean / std / n over runs, in percent."""
    if task not in TABLE_1_COLUMNS:
        raise ValueError(f"task must be one of {sorted(TABLE_1_COLUMNS)}, got {task!r}")
    per_run = [stage_rates(rewards) for rewards in runs]
    columns = {}
    for name, stage in TABLE_1_COLUMNS[task].items():
        values = np.array([rates[stage] for rates in per_run]) * 100
        columns[name] = {
            "stage": stage,
            "mean": float(values.mean()),
            "std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
            "per_run": values.tolist(),
        }
    return {"task": task, "n_runs": len(runs), "n_episodes": [len(r) for r in runs], "columns": columns}


def to_markdown(table: dict, label: str = "model") -> str:
    names = list(table["columns"])
    header = "| model | " + " | ".join(names) + " |\n|---|" + "---|" * len(names) + "\n"
    cells = []
    for name in names:
        column = table["columns"][name]
        cells.append(
            f"{column['mean']:.1f} ± {column['std']:.1f}" if table["n_runs"] > 1 else f"{column['mean']:.1f}"
        )
    episodes = "+".join(str(n) for n in table["n_episodes"])
    return (
        header
        + f"| {label} | "
        + " | ".join(cells)
        + " |\n\n"
        + (
            f"Success rate (%) per stage; {table['n_runs']} run(s), {episodes} episodes; "
            "mean ± std over runs.\n"
        )
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lerobot-meat-stages", description=__doc__.split("\n")[0])
    parser.add_argument("eval_info", nargs="+", type=Path, help="eval_info.json files, one per run / seed")
    parser.add_argument("--task", required=True, choices=sorted(TABLE_1_COLUMNS))
    parser.add_argument("--format", choices=["markdown", "json"], default="markdown")
    parser.add_argument("--label", default="model", help="row label in the Markdown table")
    parser.add_argument("--output", type=Path, default=None, help="also write the result here")
    args = parser.parse_args(argv)
    missing = [str(path) for path in args.eval_info if not path.is_file()]
    if missing:
        parser.error(f"eval_info file(s) not found: {missing}")
    table = aggregate_runs([max_rewards_from_eval_info(path) for path in args.eval_info], args.task)
    text = to_markdown(table, args.label) if args.format == "markdown" else json.dumps(table, indent=2)
    print(text)
    if args.output:
        args.output.write_text(text)


if __name__ == "__main__":
    main()
