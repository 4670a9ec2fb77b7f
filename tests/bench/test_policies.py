"""The policy benchmark on tiny dims: every model's figures, the warm-up, the memory baselines. No timing is
asserted."""

import math

import pytest
import torch

from lerobot_meat.bench import layer, policies, run_benchmark
from lerobot_meat.bench.models import build_policy, make_inputs
from lerobot_meat.bench.policies import PolicyBench
from lerobot_meat.bench.records import PolicyResults, TimingSummary
from lerobot_meat.bench.settings import MODEL_NAMES, quick_settings


def check_timing(stats: TimingSummary, repetitions: int) -> None:
    assert stats.n == len(stats.samples) == repetitions
    assert all(math.isfinite(v) and v > 0 for v in stats.samples)
    assert stats.min <= stats.q25 <= stats.median <= stats.q75 <= stats.max


def check_policy_results(results: PolicyResults, repetitions: int) -> None:
    """Plausible values for every model (positive, finite; None only where documented) and every pair."""
    assert set(results.models) == set(MODEL_NAMES)
    for name, model in results.models.items():
        for stats in (
            model.chunk_latency_ms,
            model.select_action_ms_per_step,
            model.select_action_max_step_ms,
            model.train_step_ms,
        ):
            check_timing(stats, repetitions)
        assert model.memory.weights_mb > 0
        assert model.memory.train_peak_mb >= model.memory.weights_mb
        assert model.memory.optimizer_state_mb > 0  # AdamW state exists after the warm-up steps
        assert model.chunk_page_faults >= 0 and model.train_step_page_faults >= 0
        assert model.params_total >= model.params_active_per_token > 0
        assert model.chunk_gflops > 0 and model.control_rate_hz > 0
        if name == "diffusion":  # no transformer FFN to count
            assert model.ffn_macs_per_token is None and model.ffn_macs_per_token_per_layer is None
            assert model.chunk_length == model.config["n_action_steps"]
        else:
            assert model.ffn_macs_per_token > 0
            assert model.chunk_length == model.config["chunk_size"]
    meat = results.models["meat"]
    assert meat.params_active_per_token < meat.params_total  # 2 of 4 experts skipped per token
    assert set(results.ratios) == set(results.ratio_ci95) == {"meat/act", "meat/dense_act", "diffusion/meat"}
    for pair, ratios in results.ratios.items():
        assert all(math.isfinite(value) and value > 0 for value in vars(ratios).values()), pair
        for figure, (low, high) in vars(results.ratio_ci95[pair]).items():
            assert 0 < low <= high, (pair, figure)


def test_quick_run_measures_every_figure_of_every_model(quick_run):
    assert quick_run.settings.quick and quick_run.settings.repetitions == 2
    check_policy_results(quick_run.policies, repetitions=2)
    assert (quick_run.policies.tokens.encoder, quick_run.policies.tokens.decoder) == (3, 10)  # 32x32 -> 1x1
    # ACT family: act_select_steps; Diffusion: one whole queue cycle of n_action_steps.
    diffusion_steps = quick_run.policies.models["diffusion"].config["n_action_steps"]
    assert quick_run.policies.select_action_steps == {
        "meat": 2,
        "act": 2,
        "dense_act": 2,
        "diffusion": diffusion_steps,
    }
    # Profiled: MEAT and the dense ACT (settings.profile_models), chunk and training step.
    assert set(quick_run.policies.profile) == {"meat", "dense_act"}
    assert quick_run.policies.profile["meat"].train_step.ops[0].self_ms > 0


def test_ratios_are_of_the_two_models_medians(quick_run):
    meat, dense = (quick_run.policies.models[name] for name in ("meat", "dense_act"))
    ratios = quick_run.policies.ratios["meat/dense_act"]
    assert ratios.chunk_latency == meat.chunk_latency_ms.median / dense.chunk_latency_ms.median
    assert ratios.train_peak_memory == meat.memory.train_peak_mb / dense.memory.train_peak_mb
    assert ratios.params_total == meat.params_total / dense.params_total


def test_page_fault_medians_reach_the_right_figures(monkeypatch):
    """Each figure's fault count comes from its own calls: chunk calls count 3, training steps 5, layers 7."""
    timed = policies.time_and_count_faults

    def fake_faults(fn, device):
        seconds, _ = timed(fn, device)
        return seconds, {"chunk": 3, "train_step": 5}.get(getattr(fn, "__name__", ""), 7)

    monkeypatch.setattr(policies, "time_and_count_faults", fake_faults)
    monkeypatch.setattr(layer, "time_and_count_faults", fake_faults)
    run = run_benchmark(quick_settings(models=("meat", "act"), layer_batches=(1,)))
    for model in run.policies.models.values():
        assert (model.chunk_page_faults, model.train_step_page_faults) == (3.0, 5.0)
    for case in run.layer.cases:
        assert (case.moe_page_faults, case.dense_page_faults) == (7.0, 7.0)


@pytest.mark.parametrize("warmup", [0, 2])
def test_warm_up_runs_untimed_select_action_episodes(warmup):
    settings = quick_settings(models=("act",))
    policy = build_policy("act", settings)
    bench = PolicyBench("act", policy, make_inputs(settings, 1, 1), settings)
    memory_measured_before_each_call = []

    def select_action(batch):
        memory_measured_before_each_call.append(bench.memory is not None)
        return torch.zeros(1, settings.action_dim)

    policy.select_action = select_action
    bench.warm_up(warmup, select_steps=3)
    assert memory_measured_before_each_call == [True] * (3 * warmup)  # after the memory figures, not in them
    assert bench.samples.select_mean_s == []  # untimed


def test_memory_baselines_exclude_what_meats_last_forward_left(monkeypatch):
    """MEAT keeps each MoE layer's last RoutingDecision (layer inputs included) until its next forward, which
    drops it first; a memory measurement must not count it in its baseline."""
    settings = quick_settings(models=("meat",))
    policy = build_policy("meat", settings)
    bench = PolicyBench("meat", policy, make_inputs(settings, 1, 1), settings)
    held_at_entry = []

    class RecordingPeakMemory(policies.PeakMemory):
        def __enter__(self):
            held_at_entry.append(sum(moe.last_routing is not None for moe in policy.moe_modules()))
            return super().__enter__()

    monkeypatch.setattr(policies, "PeakMemory", RecordingPeakMemory)
    bench.warm_up(1, select_steps=1)
    assert held_at_entry == [0, 0]  # inference, then training
    assert any(moe.last_routing is not None for moe in policy.moe_modules())  # the records do exist


def test_a_result_needs_the_warm_up_memory_figures():
    settings = quick_settings(models=("act",))
    bench = PolicyBench("act", build_policy("act", settings), make_inputs(settings, 1, 1), settings)
    with pytest.raises(RuntimeError, match="warm_up"):
        bench.result()
