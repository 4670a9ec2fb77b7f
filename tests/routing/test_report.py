"""`lerobot_meat.routing.report` on hand-made routing records: the per-layer statistics, the saturated-layer
exclusion (Appendix B), the table and figure files of one model, and the side-by-side comparison report."""

import json

import numpy as np
import pytest

from lerobot_meat.routing import report
from lerobot_meat.routing.records import LayerAggregate, RoutingRecords

PHASES = ["approach", "grasp", "lift"]


def synthetic_records(n_episodes=3, n_steps=12, saturate_layer=True, seed=0) -> RoutingRecords:
    """Hand-made records: layer "encoder.0" follows the phase, "decoder.0" always picks E2 (saturated)."""
    rng = np.random.default_rng(seed)
    n, layers = 4, ["encoder.0", "decoder.0"]
    episode = np.repeat(np.arange(n_episodes), n_steps)
    step = np.tile(np.arange(n_steps), n_episodes)
    phase = step * 3 // n_steps
    top1 = np.zeros((len(step), 2, n), dtype=np.float32)
    top1[np.arange(len(step)), 0, phase] = 1.0
    top1[:, 1, 2 if saturate_layer else 1] = 1.0
    aggregates = {}
    for li, name in enumerate(layers):
        agg = LayerAggregate(n)
        agg.topk_counts = top1[:, li].sum(0) * 2 + 1
        agg.top1_counts = top1[:, li].sum(0)
        agg.prob_sum = top1[:, li].sum(0)
        agg.n_tokens = len(step)
        agg.role_topk, agg.role_top1, agg.role_tokens = {("latent", 0): agg.topk_counts}, {}, {}
        agg.role_top1[("latent", 0)], agg.role_tokens[("latent", 0)] = agg.top1_counts, len(step)
        aggregates[name] = agg
    from lerobot_meat.routing.records import HiddenSample

    m = 40
    hidden = {
        "decoder.0": HiddenSample(
            hidden=rng.standard_normal((m, 6)).astype(np.float32),
            top1=rng.integers(0, n, m).astype(np.int16),
            topk=rng.integers(0, n, (m, 2)).astype(np.int16),
            record=rng.integers(0, len(step), m),
            role=np.array(["action"] * m),
            position=np.arange(m, dtype=np.int32) % 10,
        )
    }
    return RoutingRecords(
        layers=layers,
        n_experts=n,
        top_k=2,
        aggregates=aggregates,
        episode=episode,
        step=step,
        progress=step / (n_steps - 1),
        phase=phase,
        reward=np.zeros(len(step)),
        state=np.stack([step, rng.standard_normal(len(step)) * 0.01], 1).astype(np.float32),
        action=None,
        top1_fraction=top1,
        topk_fraction=top1,
        mean_prob=top1 * 0.7 + 0.075,
        hidden=hidden,
        phase_names=PHASES,
        lengths=dict.fromkeys(range(n_episodes), n_steps),
    )


def test_analyze_and_report_on_hand_made_records(tmp_path, report_files, assert_png):
    records = synthetic_records()
    result = report.write_report(records, tmp_path, label="MEAT", k=2)
    enc, dec = result["layers"]["encoder.0"], result["layers"]["decoder.0"]
    # encoder.0 follows the phase exactly: NMI 1; 3 switches in 11 pairs per episode.
    assert enc["phase_nmi"] == pytest.approx(1.0)
    assert enc["switch_rate"] == pytest.approx(2 / 11)
    assert not enc["saturated"] and dec["saturated"]
    assert dec["nn_agreement"] == dec["random_agreement"] == 1.0 and dec["switch_rate"] == 0.0
    assert result["excluded_saturated"] == ["decoder.0"]
    assert result["mean"]["switch_rate"] == pytest.approx((2 / 11 + 0) / 2)
    for name in report_files.tables + report_files.other:
        assert (tmp_path / name).stat().st_size > 0, name
    for stem in report_files.figures:
        assert_png(tmp_path / f"{stem}.png")
        assert (tmp_path / f"{stem}.csv").stat().st_size > 0
        assert json.loads((tmp_path / f"{stem}.json").read_text())
    layers_md = (tmp_path / "layers.md").read_text()
    representative = layers_md.split("### All per-layer figures")[0]
    assert "| Enc. 0 |" in representative and "| Dec. 0 |" not in representative  # Appendix B exclusion
    assert "Dec. 0" in layers_md.split("### All per-layer figures")[1]
    table3 = json.loads((tmp_path / "table3.json").read_text())
    assert table3[0]["variant"] == "MEAT" and table3[0]["phase_nmi"] == pytest.approx(0.5)  # NMI 1 and 0
    fig8 = json.loads((tmp_path / "fig8_timeline_mean.json").read_text())
    assert {row["n_episodes"] for row in fig8} == {3}


def test_usage_by_phase_shows_which_experts_serve_each_phase(tmp_path, assert_png):
    records = synthetic_records()
    records.phase[records.step == 0] = -1  # an unknown phase is left out
    report.write_report(records, tmp_path / "three", label="MEAT", k=2)
    rows = json.loads((tmp_path / "three" / "usage_by_phase.json").read_text())
    usage = {(row["layer"], row["phase_name"]): [row[f"E{i}"] for i in range(4)] for row in rows}
    assert usage == {
        ("encoder.0", "approach"): [1, 0, 0, 0],  # encoder.0 follows the phase
        ("encoder.0", "grasp"): [0, 1, 0, 0],
        ("encoder.0", "lift"): [0, 0, 1, 0],
        ("decoder.0", "approach"): [0, 0, 1, 0],  # decoder.0 always picks E2
        ("decoder.0", "grasp"): [0, 0, 1, 0],
        ("decoder.0", "lift"): [0, 0, 1, 0],
    }
    assert [row["n_records"] for row in rows[:3]] == [9, 12, 12]  # 3 episodes x (4 steps, step 0 unknown)
    assert_png(tmp_path / "three" / "usage_by_phase.png")
    assert "Expert usage by task phase" in (tmp_path / "three" / "report.md").read_text()

    records.phase[:] = 1  # one phase only: nothing to compare experts against
    report.write_report(records, tmp_path / "one", label="MEAT", k=2)
    assert not (tmp_path / "one" / "usage_by_phase.png").exists()


def test_comparison_report_puts_models_side_by_side(tmp_path, assert_png):
    a, b = synthetic_records(seed=0), synthetic_records(saturate_layer=False, seed=1)
    models = {}
    for label, records in (("MEAT", a), ("Aux-free", b)):
        models[label] = (
            records,
            report.write_report(records, tmp_path / report.slug(label), label=label, k=2),
        )
    report.write_comparison(models, tmp_path)
    rows = json.loads((tmp_path / "table3.json").read_text())
    assert [row["variant"] for row in rows] == ["MEAT", "Aux-free"]
    assert "| Aux-free |" in (tmp_path / "table3.md").read_text()
    assert_png(tmp_path / "fig6_gating_compare.png")
    assert "aux-free/fig7_timeline.png" in (tmp_path / "report.md").read_text()
