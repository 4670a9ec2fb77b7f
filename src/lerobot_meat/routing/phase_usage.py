"""Expert usage by task phase: where each layer's tokens go while the robot works on one phase (an ALOHA
stage, a Kitchen subtask). Experts that specialize by phase show up as rows that differ; uniform routing as
rows that all read 1 / N."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lerobot_meat.reporting import save_figure
from lerobot_meat.routing.records import RoutingRecords


def phase_name(names: list[str] | None, phase: int) -> str:
    return names[phase] if names and phase < len(names) else f"phase {phase}"


def phase_usage_rows(records: RoutingRecords) -> list[dict]:
    """One row per (layer, known phase): its records and each expert's mean top-K share of their tokens.

    A record's shares over the N experts sum to 1, so 1 / N in every column is uniform routing. Records of an
    unknown phase (-1), and layers that did not run for a record, are left out.
    """
    rows = []
    phases = sorted({int(p) for p in records.phase if p >= 0})
    for index, layer in enumerate(records.layers):
        for phase in phases:
            shares = records.topk_fraction[records.phase == phase, index]  # (R_phase, N)
            shares = shares[~np.isnan(shares).any(axis=1)]
            if not len(shares):
                continue
            mean = shares.mean(axis=0)
            rows.append(
                {"layer": layer, "phase": phase, "phase_name": phase_name(records.phase_names, phase)}
                | {"n_records": len(shares)}
                | {f"E{i}": float(mean[i]) for i in range(records.n_experts)}
            )
    return rows


def plot_phase_usage(
    rows: list[dict], n_experts: int, path: Path, label: str = "", by: str = "task phase"
) -> Path:
    """One heatmap per layer: phases (rows) x experts (columns), each cell the mean top-K share; `by` names
    what the frames' labels are ("task" when they are a multi-task dataset's task index)."""
    layers = list(dict.fromkeys(row["layer"] for row in rows))
    names = {row["phase"]: row["phase_name"] for row in rows}
    phases = sorted(names)
    fig = Figure(figsize=(1.0 + 2.0 * len(layers), 1.4 + 0.4 * len(phases)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(layers), squeeze=False)
    image = None
    for ax, layer in zip(axes[0], layers, strict=True):
        grid = np.full((len(phases), n_experts), np.nan)
        for row in rows:
            if row["layer"] == layer:
                grid[phases.index(row["phase"])] = [row[f"E{i}"] for i in range(n_experts)]
        image = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
        for (r, c), value in np.ndenumerate(grid):
            if np.isfinite(value):
                ax.text(c, r, f"{value:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if value < 0.5 else "black")  # fmt: skip
        ax.set_title(layer, fontsize=9)
        ax.set_xticks(range(n_experts), [f"E{i}" for i in range(n_experts)], fontsize=8)
        ax.set_yticks(range(len(phases)), [names[p] for p in phases] if ax is axes[0][0] else [], fontsize=8)
    fig.colorbar(image, ax=axes[0].tolist(), label="mean top-K share of tokens", shrink=0.9)
    title = f"Expert usage by {by}" + (f" ({label})" if label else "")
    fig.suptitle(f"{title}; uniform routing: {1 / n_experts:.2f} everywhere", fontsize=10, y=1.04)
    return save_figure(fig, path, bbox_inches="tight")
