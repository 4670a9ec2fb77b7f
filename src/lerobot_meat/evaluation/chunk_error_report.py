"""Chunk-error comparisons across models and training seeds: intervals, tables and figures.

Every checkpoint of a comparison is measured on the same held-out episodes (`chunk_error.ChunkErrors`), so
intervals resample two things in each bootstrap replicate:
- the training seeds of each model, independently (with replacement): seed-to-seed spread;
- the held-out episodes, one resample shared by all models (paired: every model saw the same episodes).
A model's value in a replicate is the mean over its resampled seeds of the error over the resampled
episodes' real targets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_meat.evaluation.chunk_error import THIRD_NAMES, ChunkErrors, thirds
from lerobot_meat.reporting import markdown_table, save_figure

BOOTSTRAP_SAMPLES = 4000
REGIONS = (*THIRD_NAMES, "all")


@dataclass(frozen=True)
class ErrorDifference:
    """Held-out error of `model` minus `reference` on one region of the chunk, with its interval."""

    model: str
    reference: str
    region: str  # "near", "middle", "distal" or "all"
    difference: float  # negative: `model` predicts better
    ci_low: float
    ci_high: float
    level: float
    n_seeds: tuple[int, int]  # (model, reference)
    n_episodes: int
    n_boot: int


@dataclass(frozen=True)
class ModelErrors:
    """One model's held-out error per region: mean and sample std over its training seeds."""

    model: str
    n_seeds: int
    mean: dict[str, float]
    std: dict[str, float]
    # phase of the frame -> region -> mean over the seeds that have frames in that phase
    phase_mean: dict[str, dict[str, float]] = field(default_factory=dict)


def _check_comparable(models: Mapping[str, Sequence[ChunkErrors]]) -> tuple[list[int], int]:
    first = next(iter(e for runs in models.values() for e in runs), None)
    if first is None:
        raise ValueError("no chunk-error results to compare")
    for name, runs in models.items():
        if not runs:
            raise ValueError(f"model {name!r} has no chunk-error results")
        for errors in runs:
            if errors.chunk_size != first.chunk_size:
                raise ValueError(
                    f"{errors.checkpoint} predicts chunks of {errors.chunk_size}, {first.checkpoint} of "
                    f"{first.chunk_size}: compare checkpoints of one chunk size"
                )
            if errors.episodes != first.episodes:
                raise ValueError(
                    f"{errors.checkpoint} was measured on other held-out episodes than {first.checkpoint}"
                )
    return first.episodes, first.chunk_size


def _region_index(chunk_size: int, region: str) -> np.ndarray:
    return np.arange(chunk_size) if region == "all" else thirds(chunk_size)[region]


def _stack(runs: Sequence[ChunkErrors], columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(seeds, E) error sums and (E,) target counts over the chunk positions `columns`."""
    sums = np.stack([run.episode_sums[:, columns].sum(axis=1) for run in runs])
    return sums, runs[0].episode_counts[:, columns].sum(axis=1)


def _replicates(
    sums: np.ndarray, counts: np.ndarray, weights: np.ndarray, seed_draws: np.ndarray
) -> np.ndarray:
    """(B,) a model's value per replicate: mean over drawn seeds of the episode-weighted error.

    sums (S, E), counts (E,), weights (B, E) episode multiplicities, seed_draws (B, S') seed indices.
    """
    per_seed = sums @ weights.T / (weights @ counts)  # (S, B)
    return np.take_along_axis(per_seed.T, seed_draws, axis=1).mean(axis=1)


def compare(
    models: Mapping[str, Sequence[ChunkErrors]],
    model: str,
    reference: str,
    n_boot: int = BOOTSTRAP_SAMPLES,
    level: float = 0.95,
    rng_seed: int = 0,
) -> list[ErrorDifference]:
    """`model` - `reference` error per region of the chunk, with percentile bootstrap intervals."""
    for name in (model, reference):
        if name not in models:
            raise ValueError(f"no chunk-error results for model {name!r}; have {sorted(models)}")
    episodes, chunk_size = _check_comparable(models)
    rng = np.random.default_rng(rng_seed)
    n_episodes = len(episodes)
    weights = rng.multinomial(n_episodes, np.full(n_episodes, 1 / n_episodes), size=n_boot).astype(float)
    draws = {
        name: rng.integers(0, len(models[name]), size=(n_boot, len(models[name])))
        for name in (model, reference)
    }
    tail = (1 - level) / 2 * 100
    results = []
    for region in REGIONS:
        columns = _region_index(chunk_size, region)
        (sums_a, counts), (sums_b, _) = _stack(models[model], columns), _stack(models[reference], columns)
        point = float((sums_a.sum(1) / counts.sum()).mean() - (sums_b.sum(1) / counts.sum()).mean())
        boot = _replicates(sums_a, counts, weights, draws[model]) - _replicates(
            sums_b, counts, weights, draws[reference]
        )
        low, high = np.percentile(boot, [tail, 100 - tail])
        results.append(
            ErrorDifference(
                model,
                reference,
                region,
                point,
                float(low),
                float(high),
                level,
                (len(models[model]), len(models[reference])),
                n_episodes,
                n_boot,
            )  # fmt: skip
        )
    return results


def model_errors(name: str, runs: Sequence[ChunkErrors]) -> ModelErrors:
    values = {region: [] for region in REGIONS}
    for run in runs:
        for region, value in {**run.by_third(), "all": run.overall()}.items():
            values[region].append(value)
    phases: dict[str, dict[str, list[float]]] = {}
    for run in runs:
        for phase, row in run.by_phase().items():
            for region, value in row.items():
                phases.setdefault(phase, {}).setdefault(region, []).append(value)
    return ModelErrors(
        model=name,
        n_seeds=len(runs),
        mean={r: float(np.mean(v)) for r, v in values.items()},
        std={r: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for r, v in values.items()},
        phase_mean={p: {r: float(np.mean(v)) for r, v in row.items()} for p, row in phases.items()},
    )


def position_bands(
    runs: Sequence[ChunkErrors], n_boot: int = 1000, level: float = 0.95, rng_seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C,) mean error per chunk position over seeds, and the (C,) low and high of its bootstrap band."""
    n_episodes = len(runs[0].episodes)
    rng = np.random.default_rng(rng_seed)
    weights = rng.multinomial(n_episodes, np.full(n_episodes, 1 / n_episodes), size=n_boot).astype(float)
    draws = rng.integers(0, len(runs), size=(n_boot, len(runs)))
    sums = np.stack([run.episode_sums for run in runs])  # (S, E, C)
    counts = runs[0].episode_counts  # (E, C)
    per_seed = np.einsum("sec,be->sbc", sums, weights) / (weights @ counts)[None]  # (S, B, C)
    boot = np.stack([per_seed[draws[:, i], np.arange(n_boot)] for i in range(len(runs))]).mean(0)  # (B, C)
    tail = (1 - level) / 2 * 100
    mean = np.mean([run.by_position() for run in runs], axis=0)
    low, high = np.percentile(boot, [tail, 100 - tail], axis=0)
    return mean, low, high


def plot_error_by_position(models: Mapping[str, Sequence[ChunkErrors]], path: Path, title: str = "") -> Path:
    """Held-out L1 error vs chunk position, one line per model with its 95% band (seeds and episodes)."""
    from matplotlib.figure import Figure  # noqa: PLC0415 - only the figures need matplotlib

    _, chunk_size = _check_comparable(models)
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    for name, runs in models.items():
        mean, low, high = position_bands(runs)
        positions = np.arange(chunk_size)
        ax.plot(positions, mean, label=f"{name} ({len(runs)} seed{'' if len(runs) == 1 else 's'})")
        ax.fill_between(positions, low, high, alpha=0.2)
    for edge in [idx[0] for idx in thirds(chunk_size).values()][1:]:
        ax.axvline(edge - 0.5, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("position in the predicted chunk (control steps ahead)")
    ax.set_ylabel("held-out L1 error (normalized actions)")
    ax.set_title(
        title or "Held-out chunk error by position\n(band: 95%, seeds and episodes resampled)", fontsize=10
    )
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, Path(path))


def plot_decoder_usage(runs: Sequence[ChunkErrors], path: Path, title: str = "") -> Path | None:
    """Expert share of top-k slots vs chunk position, one row per seed and one column per decoder layer (an
    expert's index means nothing across seeds, so seeds are not averaged); None for a dense model."""
    layers = sorted(runs[0].decoder_usage)
    if not layers:
        return None
    from matplotlib.figure import Figure  # noqa: PLC0415 - only the figures need matplotlib

    fig = Figure(figsize=(4.5 * len(layers), 2.6 * len(runs)))
    axes = fig.subplots(len(runs), len(layers), squeeze=False, sharex=True)
    for index, (row, run) in enumerate(zip(axes, runs, strict=True)):
        for ax, layer in zip(row, layers, strict=True):
            usage = run.decoder_usage[layer]  # (C, N)
            ax.stackplot(np.arange(usage.shape[0]), usage.T, labels=[f"E{i}" for i in range(usage.shape[1])])
            ax.set_title(f"run {index}: {layer}", fontsize=9)
            ax.set_ylim(0, 1)
        row[0].set_ylabel("share of top-k slots")
    for ax in axes[-1]:
        ax.set_xlabel("chunk position")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    fig.suptitle(title or "Decoder routing by chunk position")
    fig.tight_layout()
    return save_figure(fig, Path(path))


def to_markdown(rows: Sequence[ModelErrors], differences: Sequence[ErrorDifference]) -> str:
    """The per-model table (mean ± std over seeds per region) and the differences with their intervals."""
    per_model = markdown_table(
        ["model", "near", "middle", "distal", "all", "seeds"],
        [[row.model, *(f"{row.mean[r]:.4f} ± {row.std[r]:.4f}" for r in REGIONS), str(row.n_seeds)]
         for row in rows],
    )  # fmt: skip
    compared = markdown_table(
        ["model", "reference", "region", "difference", "95% CI", "seeds", "episodes"],
        [[d.model, d.reference, d.region, f"{d.difference:+.4f}", f"[{d.ci_low:+.4f}, {d.ci_high:+.4f}]",
          f"{d.n_seeds[0]} vs {d.n_seeds[1]}", str(d.n_episodes)] for d in differences],
    )  # fmt: skip
    text = (
        f"{per_model}\nHeld-out L1 error in normalized action units (mean ± std over training seeds).\n\n"
        f"{compared}\nIntervals: percentile bootstrap resampling each model's training seeds and the shared "
        "held-out episodes (paired).\n"
    )
    phases = list(dict.fromkeys(p for row in rows for p in row.phase_mean))
    if phases:
        by_phase = markdown_table(
            ["model", *phases],
            [[row.model, *(f"{row.phase_mean[p]['all']:.4f} / {row.phase_mean[p]['distal']:.4f}"
                           if p in row.phase_mean else "n/a" for p in phases)] for row in rows],
        )  # fmt: skip
        text += f"\n{by_phase}\nBy the phase of the frame the chunk was predicted at: all positions / "
        text += "distal third.\n"
    return text


@dataclass
class ChunkErrorTable:
    """The chunk-error results of one task: every model's errors and the requested comparisons."""

    models: list[ModelErrors]
    differences: list[ErrorDifference]


def chunk_error_table(
    models: Mapping[str, Sequence[ChunkErrors]],
    pairs: Sequence[tuple[str, str]],
    n_boot: int = BOOTSTRAP_SAMPLES,
) -> ChunkErrorTable:
    """Per-model errors, and `model - reference` per region for the pairs whose models both have results."""
    differences = [
        d for model, reference in pairs if model in models and reference in models
        for d in compare(models, model, reference, n_boot=n_boot)
    ]  # fmt: skip
    return ChunkErrorTable([model_errors(name, runs) for name, runs in models.items()], differences)


def to_dict(table: ChunkErrorTable) -> dict:
    return {
        "models": {row.model: asdict(row) for row in table.models},
        "differences": [asdict(d) for d in table.differences],
    }
