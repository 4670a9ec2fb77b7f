"""Timing summaries and the paired-bootstrap interval of a ratio of medians."""

import pytest

from lerobot_meat.bench.stats import median_count, ratio_interval, summarize


def test_summary_is_in_milliseconds_with_inclusive_quartiles_and_samples_in_run_order():
    stats = summarize([0.004, 0.001, 0.003, 0.002, 0.005])
    assert stats.median == pytest.approx(3.0) and stats.mean == pytest.approx(3.0)
    assert (stats.min, stats.max) == (pytest.approx(1.0), pytest.approx(5.0))
    assert (stats.q25, stats.q75) == (pytest.approx(2.0), pytest.approx(4.0))
    assert stats.n == 5
    assert stats.samples == pytest.approx([4.0, 1.0, 3.0, 2.0, 5.0])
    single = summarize([0.002])
    assert single.q25 == single.median == single.q75 == pytest.approx(2.0)


def test_ratio_interval_is_paired_by_repetition():
    # Both models slow down together in repetitions 2-3 (machine drift): every paired ratio is exactly 1.1,
    # so every bootstrap replicate of the ratio of medians is 1.1 too, however wide each model's own spread.
    denominator = [1.0, 1.0, 5.0, 5.0, 1.0]
    numerator = [1.1 * value for value in denominator]
    low, high = ratio_interval(numerator, denominator)
    assert low == pytest.approx(1.1) and high == pytest.approx(1.1)
    # Unpaired noise widens it, around the ratio of medians.
    low, high = ratio_interval([1.0, 1.3, 0.9, 1.2, 1.1], [1.0, 1.0, 1.1, 0.9, 1.0])
    assert low < 1.1 < high
    # It is an interval for the ratio of medians (2 / 2 = 1 here, stable under resampling), not for the median
    # of the per-repetition ratios (0.33 x 40, 2.0 x 30, 1.5 x 40: median 1.5).
    pairs = [(1.0, 3.0)] * 40 + [(2.0, 1.0)] * 30 + [(3.0, 2.0)] * 40
    numerator, denominator = zip(*pairs, strict=True)
    assert ratio_interval(list(numerator), list(denominator)) == (1.0, 1.0)
    assert ratio_interval([3.0], [2.0]) == (1.5, 1.5)
    with pytest.raises(ValueError, match="equal, non-empty"):
        ratio_interval([1.0], [1.0, 2.0])


def test_median_count_is_a_float():
    assert median_count([3, 1, 2, 10]) == 2.5
    assert isinstance(median_count([3]), float)
