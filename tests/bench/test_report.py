"""Target verdicts with thresholds given as parameters, and the Markdown tables."""

import pytest

from lerobot_meat.bench.report import PerformanceTargets, evaluate_targets, markdown_report, target_verdict

LENIENT = PerformanceTargets(layer_max=1e9, policy_max=1e9, diffusion_min=0.0)
IMPOSSIBLE = PerformanceTargets(layer_max=0.0, policy_max=0.0, diffusion_min=1e9)


@pytest.mark.parametrize(
    "value,ci95,threshold,at_most,met,decided",
    [
        (1.05, (1.02, 1.08), 1.10, True, True, True),
        (1.09, (1.05, 1.14), 1.10, True, True, False),
        (1.12, (1.05, 1.14), 1.10, True, False, False),
        (1.20, (1.15, 1.25), 1.10, True, False, True),
        (30.0, (25.0, 35.0), 16.0, False, True, True),
        (17.0, (14.0, 20.0), 16.0, False, True, False),
        (10.0, (8.0, 12.0), 16.0, False, False, True),
    ],
)
def test_target_verdict_and_whether_its_interval_decides_it(value, ci95, threshold, at_most, met, decided):
    verdict = target_verdict("t", value, ci95, threshold, at_most=at_most)
    assert (verdict.met, verdict.decided) == (met, decided)
    assert verdict.threshold == f"{'<=' if at_most else '>='} {threshold}"


def test_every_layer_case_and_policy_pair_is_judged_against_the_given_thresholds(quick_run):
    verdicts = evaluate_targets(quick_run, LENIENT)
    # Layer cases + MEAT/dense chunk and train + Diffusion/MEAT chunk.
    assert len(verdicts) == len(quick_run.layer.cases) + 3 == 8 + 3
    assert all(verdict.met and verdict.decided for verdict in verdicts)
    assert not any(verdict.met for verdict in evaluate_targets(quick_run, IMPOSSIBLE))
    thresholds = {
        verdict.threshold for verdict in evaluate_targets(quick_run, PerformanceTargets(1.5, 2.5, 7.0))
    }
    assert thresholds == {"<= 1.5", "<= 2.5", ">= 7.0"}
    policy = [verdict for verdict in verdicts if verdict.target.startswith("MEAT / FLOP-matched dense ACT")]
    ratios = quick_run.policies.ratios["meat/dense_act"]
    assert [verdict.value for verdict in policy] == [ratios.chunk_latency, ratios.train_step]


def test_markdown_has_every_table_of_the_run(quick_run):
    report = markdown_report(quick_run, evaluate_targets(quick_run, LENIENT))
    assert "QUICK MODE" in report
    for label in (
        "| MEAT |",
        "| ACT |",
        "| Dense ACT (FLOP-matched) |",
        "| Diffusion Policy |",
        "| meat/act |",
        "Host minor page faults per call (median), chunk / train step: MEAT ",
        "| Host page faults / call, MoE / dense |",
        "| MoE layer / dense layer, inference, decoder tokens, batch 1 |",
        "| Diffusion / MEAT, chunk_latency |",
        "| meat chunk |",
        "| dense_act train_step |",
        "| layer moe_inference |",
    ):
        assert label in report
    assert "| Target |" not in markdown_report(quick_run, [])  # no verdicts, no table
