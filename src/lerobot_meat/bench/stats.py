"""Summaries of repeated timings and paired-bootstrap intervals for ratios of two models' medians."""

from __future__ import annotations

import statistics

import numpy as np

from lerobot_meat.bench.records import Interval, TimingSummary


def summarize(seconds: list[float]) -> TimingSummary:
    """Median and spread of a list of durations, in milliseconds."""
    ms = sorted(s * 1e3 for s in seconds)
    quartiles = statistics.quantiles(ms, n=4, method="inclusive") if len(ms) > 1 else [ms[0]] * 3
    return TimingSummary(
        median=statistics.median(ms),
        mean=statistics.fmean(ms),
        min=ms[0],
        max=ms[-1],
        q25=quartiles[0],
        q75=quartiles[2],
        n=len(ms),
        samples=[s * 1e3 for s in seconds],
    )


def ratio_interval(
    numerator_samples: list[float], denominator_samples: list[float], n_boot: int = 2000, seed: int = 0
) -> Interval:
    """Percentile-bootstrap 95% interval of median(numerator) / median(denominator), paired by repetition.

    Sample i of both lists comes from the same interleaved repetition, so a replicate resamples repetitions
    (keeping each pair together): a slow stretch of the machine then moves both medians together instead of
    widening the interval. With a single repetition the interval is that repetition's ratio. With few
    repetitions (say 5) the endpoints are single repetitions' ratios and the coverage is only approximate:
    use 15 or more where a verdict depends on it.
    """
    numerator, denominator = np.asarray(numerator_samples), np.asarray(denominator_samples)
    if numerator.shape != denominator.shape or numerator.size == 0:
        raise ValueError(f"need equal, non-empty sample lists, got {numerator.size} and {denominator.size}")
    picks = np.random.default_rng(seed).integers(0, numerator.size, size=(n_boot, numerator.size))
    replicates = np.median(numerator[picks], axis=1) / np.median(denominator[picks], axis=1)
    low, high = np.percentile(replicates, [2.5, 97.5])
    return float(low), float(high)


def median_count(counts: list[int]) -> float:
    """The median of per-call counts (page faults), as the float the results hold."""
    return float(statistics.median(counts))
