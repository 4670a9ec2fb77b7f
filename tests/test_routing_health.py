"""`lerobot_meat.routing_health` (policy core): the effective number of experts from top-K counts against
`routing.metrics.balance_metrics`, and the training-time collapse warning of `CollapseMonitor`."""

import logging
import math

import numpy as np
import pytest

from lerobot_meat.routing.metrics import balance_metrics
from lerobot_meat.routing_health import CollapseMonitor, effective_experts_from_counts


def test_effective_experts_from_counts_matches_balance_metrics():
    counts = np.array([[5, 5, 5, 5], [10, 0, 0, 0], [3, 1, 0, 2], [0, 0, 0, 0]])
    got = effective_experts_from_counts(counts)
    for row, value in zip(counts[:3], got[:3], strict=True):
        assert value == pytest.approx(balance_metrics(row)["effective_experts"], abs=1e-9)
    assert math.isnan(got[3])


def test_collapse_monitor_warns_once_after_m_collapsed_steps_and_rearms(caplog):
    monitor = CollapseMonitor(threshold=1.1, patience=3, layer_names=["encoder.0", "decoder.0"])
    fired = []
    with caplog.at_level(logging.WARNING, logger="lerobot_meat.routing_health"):
        for values in ([1.0, 3.0], [1.05, 3.0], [1.0, float("nan")], [1.0, 3.0], [1.0, 3.0]):
            fired.append(monitor.update(values))
        assert fired == [[], [], ["encoder.0"], [], []]  # NaN neither breaks nor extends decoder's streak
        assert len(caplog.records) == 1 and "encoder.0" in caplog.text
        fired = [monitor.update(v) for v in ([2.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0])]
    # encoder.0 recovered at the first step, then collapsed again for 3 steps; decoder.0 collapsed for 4.
    assert fired == [[], [], ["decoder.0"], ["encoder.0"]]


def test_collapse_monitor_accepts_a_mapping_and_keeps_one_counter_per_layer():
    """Its cost is measured in docs/routing.md; here: the state stays one counter per layer, whatever the
    number of steps (nothing grows with training length)."""
    monitor = CollapseMonitor(patience=2)
    assert monitor.update({"dec.0": 1.0, "dec.1": 2.0}) == []
    assert monitor.update({"dec.0": 1.0, "dec.1": 2.0}) == ["dec.0"]
    values = np.full(15, 1.0)  # the paper's 15 MoE layers, all collapsed
    monitor = CollapseMonitor(patience=3)
    fired = [monitor.update(values) for _ in range(1000)]
    assert [len(names) for names in fired[:4]] == [0, 0, 15, 0]  # once per collapse, at the patience
    assert monitor.streak.shape == (15,) and monitor.step == 1000 and int(monitor.streak.max()) == 1000


def test_collapse_monitor_state_survives_a_json_round_trip_and_keeps_counting():
    """A resumed run restores the counters: a streak started before the checkpoint fires on time after it,
    and a warning already given is not given again."""
    import json

    monitor = CollapseMonitor(patience=3)
    for _ in range(2):
        monitor.update({"encoder.0": 1.0, "decoder.0": 1.0})
    monitor.streak[1] = 5  # decoder.0 already collapsed (and warned) before
    monitor.warned[1] = True
    resumed = CollapseMonitor(patience=3)
    resumed.load_state_dict(json.loads(json.dumps(monitor.state_dict())))
    assert resumed.step == 2 and resumed.layer_names == ["encoder.0", "decoder.0"]
    assert resumed.update({"encoder.0": 1.0, "decoder.0": 1.0}) == ["encoder.0"]  # the 3rd collapsed step
    assert resumed.step == 3 and resumed.streak.tolist() == [3, 6]
    fresh = CollapseMonitor(patience=3)
    assert fresh.load_state_dict(CollapseMonitor().state_dict()) is None and fresh.streak is None
