"""The routing report's figures (Figs. 6, 7, 8 and 10) and the data behind each, drawn on
`matplotlib.figure.Figure` objects (Agg canvas), so no global pyplot state or display is involved."""

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from lerobot_meat.reporting import save_figure
from lerobot_meat.routing.analysis import phase_label
from lerobot_meat.routing.metrics import pca_projection
from lerobot_meat.routing.records import RoutingRecords, short_layer_name

EXPERT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")
PHASE_COLORS = ("#8dd3c7", "#fdb462", "#bebada", "#fb8072", "#80b1d3", "#b3de69", "#fccde5", "#d9d9d9")


def sample_records(records: RoutingRecords, n: int = 6, episode: int | None = None) -> np.ndarray:
    """Up to n record indices spread evenly over one episode (the first by default), in step order."""
    if records.n_records == 0:
        return np.zeros(0, dtype=np.int64)
    episode = int(records.episode[0]) if episode is None else episode
    rows = np.flatnonzero(records.episode == episode)
    rows = rows[np.argsort(records.step[rows], kind="stable")]
    picks = np.unique(np.linspace(0, len(rows) - 1, min(n, len(rows))).round().astype(int))
    return rows[picks]


def fig6_data(records: RoutingRecords, picks: np.ndarray, label: str = "") -> list[dict]:
    rows = []
    for r in picks:
        for li, name in enumerate(records.layers):
            for e in range(records.n_experts):
                rows.append(
                    {
                        "model": label,
                        "record": int(r),
                        "episode": int(records.episode[r]),
                        "step": int(records.step[r]),
                        "layer": name,
                        "expert": e,
                        "mean_router_prob": float(records.mean_prob[r, li, e]),
                    }
                )
    return rows


def plot_fig6(models: Sequence[tuple[str, RoutingRecords, np.ndarray]], path: Path) -> Path:
    """Fig. 6: per sampled timestep, the experts x layers matrix of mean router probabilities.

    One block of panels per model (blue for the first, red for the second, as in the paper), at most three
    panels a row; each panel is scaled to its own min-max, as the paper normalizes each image separately.
    """
    n_picks = max(len(picks) for _, _, picks in models) or 1
    n_cols = min(3, n_picks)
    n_rows = math.ceil(n_picks / n_cols)
    cmaps = ("Blues", "Reds", "Greens", "Purples")
    n_layers = max(len(records.layers) for _, records, _ in models)
    panel_w = max(2.2 + 0.42 * n_layers, 3.4)
    fig = Figure(figsize=(panel_w * n_cols, (2.7 * n_rows + 0.5) * len(models) + 0.6), layout="constrained")
    subfigs = fig.subfigures(len(models), 1, squeeze=False)[:, 0]
    for m, (label, records, picks) in enumerate(models):
        sub = subfigs[m]
        sub.suptitle(label, fontsize=11, fontweight="bold")
        axes = sub.subplots(n_rows, n_cols, squeeze=False).ravel()
        short = [short_layer_name(name) for name in records.layers]
        for c, ax in enumerate(axes):
            if c >= len(picks):
                ax.set_axis_off()
                continue
            r = picks[c]
            matrix = records.mean_prob[r].T  # (N, L)
            low, high = np.nanmin(matrix), np.nanmax(matrix)
            high = high if high > low else low + 1e-6
            image = ax.imshow(matrix, cmap=cmaps[m % len(cmaps)], vmin=low, vmax=high, aspect="auto")
            ax.set_title(f"episode {records.episode[r]}, step {records.step[r]}", fontsize=9)
            ax.set_xticks(range(len(short)), short, rotation=90, fontsize=7)
            ax.set_yticks(range(records.n_experts), [f"E{e}" for e in range(records.n_experts)], fontsize=8)
            if len(short) <= 12:  # values stay legible up to the paper's 11 layers
                for (e, li), value in np.ndenumerate(matrix):
                    color = "white" if value > (low + high) / 2 else "black"
                    ax.text(li, e, f"{value:.2f}", ha="center", va="center", fontsize=6, color=color)
            if c % n_cols == 0:
                ax.set_ylabel("expert")
            cbar = sub.colorbar(image, ax=ax, shrink=0.85)
            cbar.ax.tick_params(labelsize=6)
    fig.suptitle(
        "Fig. 6-style gating samples: mean router probability per expert (rows) and MoE layer (columns)\n"
        "at sampled inference timesteps, each panel scaled to its own min-max",
        fontsize=10,
    )
    return save_figure(fig, path)


def _step_edges(steps: np.ndarray, end: float | None = None) -> np.ndarray:
    """Column edges so that each record spans from its step to the next record's (its action chunk).

    The last record ends at `end` (the episode length) when given, else one record spacing later.
    """
    steps = np.asarray(steps, dtype=np.float64)
    gap = steps[-1] - steps[-2] if len(steps) > 1 else 1.0
    last = steps[-1] + gap if end is None or end <= steps[-1] else min(end, steps[-1] + gap)
    return np.concatenate([steps, [last]])


def _phase_band(ax, edges: np.ndarray, phases: np.ndarray, records: RoutingRecords, title: str) -> list:
    """Colour the spans of a timeline by phase and name each run of a phase wide enough to hold its name.

    Returns legend handles of the phases present.
    """
    present = sorted({int(p) for p in phases})
    for i, p in enumerate(phases):
        color = PHASE_COLORS[int(p) % len(PHASE_COLORS)] if p >= 0 else "white"
        ax.axvspan(edges[i], edges[i + 1], color=color)
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            width = edges[i] - edges[start]
            if width >= 0.08 * (edges[-1] - edges[0]):
                middle = (edges[start] + edges[i]) / 2
                ax.text(
                    middle,
                    0.5,
                    phase_label(records, int(phases[start])),
                    ha="center",
                    va="center",
                    fontsize=8,
                )
            start = i
    ax.set_yticks([])
    ax.set_xlim(edges[0], edges[-1])
    ax.set_title(title, fontsize=10)
    ax.tick_params(labelbottom=False)
    return [
        Patch(color=PHASE_COLORS[p % len(PHASE_COLORS)] if p >= 0 else "white", label=phase_label(records, p))
        for p in present
    ]


def _timeline_figure(
    records: RoutingRecords,
    steps: np.ndarray,
    values: np.ndarray,
    phases: np.ndarray | None,
    title: str,
    colorbar_label: str,
    path: Path,
    end: float | None = None,
) -> Path:
    """Heatmaps experts x time, one per layer, under an optional phase band. values: (T, L, N)."""
    n_layers = len(records.layers)
    has_band = phases is not None and (phases >= 0).any()
    ratios = ([0.35] if has_band else []) + [1.0] * n_layers
    fig = Figure(figsize=(10, 0.9 + 1.05 * len(ratios)), layout="constrained")
    axes = fig.subplots(len(ratios), 1, sharex=True, gridspec_kw={"height_ratios": ratios}, squeeze=False)[
        :, 0
    ]
    edges = _step_edges(steps, end)
    handles = []
    if has_band:
        handles = _phase_band(axes[0], edges, phases, records, title)
        layer_axes = axes[1:]
    else:
        layer_axes = axes
        layer_axes[0].set_title(title, fontsize=10)
    mesh = None
    for li, ax in enumerate(layer_axes):
        mesh = ax.pcolormesh(
            edges, np.arange(records.n_experts + 1) - 0.5, values[:, li].T, cmap="Blues", vmin=0, vmax=1
        )
        ax.set_yticks(range(records.n_experts), [f"E{e}" for e in range(records.n_experts)], fontsize=7)
        ax.set_ylabel(short_layer_name(records.layers[li]), rotation=0, ha="right", va="center", fontsize=8)
        ax.invert_yaxis()
    layer_axes[-1].set_xlabel("time step (each column: one policy inference, until the next)")
    layer_axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    if mesh is not None:
        fig.colorbar(mesh, ax=list(layer_axes), label=colorbar_label, shrink=0.9)
    if handles:
        fig.legend(
            handles=handles, loc="outside lower center", ncols=min(len(handles), 6), title="phase", fontsize=8
        )
    return save_figure(fig, path)


def fig7_data(records: RoutingRecords, episode: int) -> list[dict]:
    rows = np.flatnonzero(records.episode == episode)
    rows = rows[np.argsort(records.step[rows], kind="stable")]
    out = []
    for r in rows:
        for li, name in enumerate(records.layers):
            for e in range(records.n_experts):
                out.append(
                    {
                        "episode": episode,
                        "step": int(records.step[r]),
                        "phase": phase_label(records, int(records.phase[r])),
                        "layer": name,
                        "expert": e,
                        "top1_fraction": float(records.top1_fraction[r, li, e]),
                    }
                )
    return out


def plot_fig7(records: RoutingRecords, episode: int, path: Path, label: str = "") -> Path:
    """Fig. 7/9: per-layer expert timeline of one rollout (top-1 expert-token fraction per inference)."""
    rows = np.flatnonzero(records.episode == episode)
    rows = rows[np.argsort(records.step[rows], kind="stable")]
    return _timeline_figure(
        records,
        records.step[rows],
        records.top1_fraction[rows],
        records.phase[rows],
        f"Fig. 7/9-style expert gating over time{f' ({label})' if label else ''}: episode {episode}",
        "top-1 expert-token fraction",
        path,
        end=(records.lengths or {}).get(int(episode)),
    )


def timeline_mean(records: RoutingRecords) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Top-1 fraction averaged over episodes at each step.

    Returns:
        steps (T,), mean top-1 fraction (T, L, N), episodes contributing (T,), majority phase (T,) (-1 none).
    """
    steps = np.unique(records.step)
    mean = np.full((len(steps), len(records.layers), records.n_experts), np.nan)
    counts = np.zeros(len(steps), dtype=np.int64)
    majority = np.full(len(steps), -1, dtype=np.int64)
    for i, s in enumerate(steps):
        rows = records.step == s
        with warnings.catch_warnings():  # a layer that did not run at this step stays NaN, silently
            warnings.simplefilter("ignore", RuntimeWarning)
            mean[i] = np.nanmean(records.top1_fraction[rows], axis=0)
        counts[i] = len(np.unique(records.episode[rows]))
        known = records.phase[rows][records.phase[rows] >= 0]
        if known.size:
            majority[i] = np.bincount(known).argmax()
    return steps, mean, counts, majority


def fig8_data(records: RoutingRecords) -> list[dict]:
    steps, mean, counts, majority = timeline_mean(records)
    return [
        {
            "step": int(s),
            "n_episodes": int(counts[i]),
            "phase": phase_label(records, int(majority[i])),
            "layer": name,
            "expert": e,
            "mean_top1_fraction": float(mean[i, li, e]),
        }
        for i, s in enumerate(steps)
        for li, name in enumerate(records.layers)
        for e in range(records.n_experts)
    ]


def plot_fig8(records: RoutingRecords, path: Path, label: str = "") -> Path:
    """Fig. 8: top-1 expert-token fraction averaged over rollouts per layer, under a majority-phase band."""
    steps, mean, counts, majority = timeline_mean(records)
    n_ep = len(np.unique(records.episode))
    return _timeline_figure(
        records,
        steps,
        mean,
        majority,
        f"Fig. 8-style expert activation averaged over {n_ep} episode(s){f' ({label})' if label else ''}"
        + (" - band: majority phase" if (majority >= 0).any() else ""),
        "mean top-1 expert-token fraction",
        path,
        end=max(records.lengths.values()) if records.lengths else None,
    )


def fig10_data(records: RoutingRecords, layer: str) -> tuple[list[dict], dict]:
    """PCA of the sampled hidden states of one layer, with expert, phase and progress per point."""
    sample = records.hidden.get(layer)
    if sample is None or len(sample.hidden) < 2:
        return [], {"layer": layer, "n_points": 0}
    projected, ratio = pca_projection(sample.hidden, 2)
    rows = []
    for i in range(len(projected)):
        rec = int(sample.record[i])
        known = 0 <= rec < records.n_records
        rows.append(
            {
                "pc1": float(projected[i, 0]),
                "pc2": float(projected[i, 1]) if projected.shape[1] > 1 else 0.0,
                "expert": int(sample.top1[i]),
                "phase": int(records.phase[rec]) if known else -1,
                "phase_name": phase_label(records, int(records.phase[rec])) if known else "unknown",
                "progress": float(records.progress[rec]) if known else float("nan"),
                "episode": int(records.episode[rec]) if known else -1,
                "step": int(records.step[rec]) if known else -1,
                "role": str(sample.role[i]),
                "position": int(sample.position[i]),
            }
        )
    return rows, {"layer": layer, "n_points": len(rows), "explained_variance_ratio": ratio.tolist()}


def plot_fig10(records: RoutingRecords, rows: list[dict], meta: dict, path: Path, label: str = "") -> Path:
    """Fig. 10: the same PCA projection coloured by selected (top-1) expert and by phase (or progress)."""
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    ax_expert, ax_phase = fig.subplots(1, 2)
    pcs = np.array([[r["pc1"], r["pc2"]] for r in rows]).reshape(-1, 2)
    experts = np.array([r["expert"] for r in rows], dtype=int)
    for e in range(records.n_experts):
        chosen = experts == e
        ax_expert.scatter(
            *pcs[chosen].T,
            s=10,
            alpha=0.7,
            color=EXPERT_COLORS[e % len(EXPERT_COLORS)],
            label=f"E{e} ({chosen.sum()})",
        )
    ax_expert.legend(title="selected expert", fontsize=8, markerscale=2)
    ax_expert.set_title("coloured by selected (top-1) expert", fontsize=10)
    phases = np.array([r["phase"] for r in rows], dtype=int)
    if (phases >= 0).any():
        for p in sorted(set(phases.tolist())):
            chosen = phases == p
            color = PHASE_COLORS[p % len(PHASE_COLORS)] if p >= 0 else "#cccccc"
            ax_phase.scatter(
                *pcs[chosen].T,
                s=10,
                alpha=0.8,
                color=color,
                edgecolors="#555555",
                linewidths=0.2,
                label=phase_label(records, p),
            )
        ax_phase.legend(title="phase", fontsize=8, markerscale=2)
        ax_phase.set_title("coloured by task phase", fontsize=10)
    else:
        progress = np.array([r["progress"] for r in rows], dtype=float)
        points = ax_phase.scatter(*pcs.T, s=10, alpha=0.8, c=progress, cmap="viridis", vmin=0, vmax=1)
        fig.colorbar(points, ax=ax_phase, label="rollout progress")
        ax_phase.set_title("coloured by rollout progress (no phase labels)", fontsize=10)
    ratio = meta.get("explained_variance_ratio", [float("nan")] * 2) + [float("nan")]
    for ax in (ax_expert, ax_phase):
        ax.set_xlabel(f"PC 1 ({100 * ratio[0]:.1f}% variance)")
        ax.set_ylabel(f"PC 2 ({100 * ratio[1]:.1f}% variance)")
    fig.suptitle(
        f"Fig. 10-style PCA of hidden states before routing, {short_layer_name(meta['layer'])}"
        f"{f' ({label})' if label else ''}: {len(rows)} sampled tokens",
        fontsize=11,
    )
    return save_figure(fig, path)
