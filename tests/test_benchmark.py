"""The benchmark's --quick mode end to end on tiny dims, and its FLOP accounting. No timing is asserted."""

import contextlib
import json
import math
import mmap

import pytest
import torch

from lerobot_meat import benchmark
from lerobot_meat.benchmark import MEMORY_FIELDS, MODEL_FIELDS, MODEL_NAMES, STAT_FIELDS

TIMED_FIELDS = ("chunk_latency_ms", "select_action_ms_per_step", "select_action_max_step_ms", "train_step_ms")
RATIO_FIELDS = (
    "chunk_latency",
    "select_action_per_step",
    "train_step",
    "params_total",
    "params_active_per_token",
    "chunk_gflops",
    "train_peak_memory",
)


@pytest.fixture(scope="module")
def quick_results() -> dict:
    return benchmark.run_benchmark(benchmark.quick_settings())


def check_model_entries(results: dict, repetitions: int) -> None:
    """Every model has every field, with plausible values (positive, finite; None only where documented)."""
    assert set(results["models"]) == set(MODEL_NAMES)
    for name, model in results["models"].items():
        missing = set(MODEL_FIELDS) - set(model)
        assert not missing, f"{name} lacks {missing}"
        for key in TIMED_FIELDS:
            stats = model[key]
            assert set(STAT_FIELDS) <= set(stats), (name, key)
            assert stats["n"] == len(stats["samples"]) == repetitions
            assert all(math.isfinite(v) and v > 0 for v in stats["samples"]), (name, key)
            assert stats["min"] <= stats["q25"] <= stats["median"] <= stats["q75"] <= stats["max"]
        assert set(MEMORY_FIELDS) <= set(model["memory"]), name
        assert model["memory"]["weights_mb"] > 0
        assert model["memory"]["train_peak_mb"] >= model["memory"]["weights_mb"]
        assert model["memory"]["optimizer_state_mb"] > 0  # AdamW state exists after the warm-up steps
        assert model["chunk_page_faults"] >= 0 and model["train_step_page_faults"] >= 0
        assert model["params_total"] >= model["params_active_per_token"] > 0
        assert model["chunk_gflops"] > 0 and model["control_rate_hz"] > 0
        if name == "diffusion":  # no transformer FFN to count
            assert model["ffn_macs_per_token"] is None and model["ffn_macs_per_token_per_layer"] is None
            assert model["chunk_length"] == model["config"]["n_action_steps"]
        else:
            assert model["ffn_macs_per_token"] > 0
            assert model["chunk_length"] == model["config"]["chunk_size"]
    meat = results["models"]["meat"]
    assert meat["params_active_per_token"] < meat["params_total"]  # 2 of 4 experts skipped per token
    assert (
        set(results["ratios"])
        == set(results["ratio_ci95"])
        == {"meat/act", "meat/dense_act", "diffusion/meat"}
    )
    for pair, ratios in results["ratios"].items():
        assert set(RATIO_FIELDS) <= set(ratios)
        assert all(math.isfinite(value) and value > 0 for value in ratios.values())
        for figure, (low, high) in results["ratio_ci95"][pair].items():
            assert 0 < low <= high, (pair, figure)


def test_quick_run_has_every_field_for_every_model(quick_results):
    settings = quick_results["settings"]
    assert settings["quick"] and settings["repetitions"] == 2
    check_model_entries(quick_results, repetitions=2)
    assert quick_results["tokens"] == {"encoder": 3, "decoder": 10}  # 32x32 image -> 1x1 feature map
    layer = quick_results["layer"]
    assert len(layer["cases"]) == 2 * 2 * 2  # batches {1, 2} x {decoder, encoder} x {inference, fwd+bwd}
    for case in layer["cases"]:
        assert case["ratio"] > 0 and set(STAT_FIELDS) <= set(case["moe_ms"]) and case["moe_ms"]["n"] == 2
        assert 0 < case["ratio_ci95"][0] <= case["ratio_ci95"][1]
        assert case["moe_page_faults"] >= 0 and case["dense_page_faults"] >= 0
    assert [case["tokens"] for case in layer["cases"][::2]] == [10, 3, 20, 6]
    # Layer cases + MEAT/dense chunk and train + Diffusion/MEAT chunk; `met` is computed, never asserted.
    assert len(quick_results["targets"]) == 8 + 3
    for target in quick_results["targets"]:
        assert isinstance(target["met"], bool) and isinstance(target["decided"], bool)
        assert len(target["ci95"]) == 2
    json.dumps(quick_results)  # JSON-serializable as is
    report = benchmark.markdown_report(quick_results)
    assert "QUICK MODE" in report
    for label in (
        "| MEAT |",
        "| ACT |",
        "| Dense ACT (FLOP-matched) |",
        "| Diffusion Policy |",
        "| meat/act |",
        "Host minor page faults per call (median), chunk / train step: MEAT ",
        "| Host page faults / call, MoE / dense |",
    ):
        assert label in report


def test_flop_matched_dense_model_has_meat_active_ffn_flops(quick_results):
    """Counted (FlopCounterMode over real forwards), layer by layer and in total, not computed by formula."""
    meat, act, dense = (quick_results["models"][name] for name in ("meat", "act", "dense_act"))
    assert dense["config"]["dim_feedforward"] == 3 * meat["config"]["dim_feedforward"]
    assert dense["ffn_macs_per_token_per_layer"] == meat["ffn_macs_per_token_per_layer"]
    assert dense["ffn_macs_per_token"] == meat["ffn_macs_per_token"]
    # ACT has one expert's width: a third of the active FFN work.
    assert act["ffn_macs_per_token"] * 3 == meat["ffn_macs_per_token"]
    # A dense FFN does D*F + F*D MACs per token: the counter agrees with that definition.
    dim, ff = dense["config"]["dim_model"], dense["config"]["dim_feedforward"]
    assert dense["ffn_macs_per_token_per_layer"][0] == 2 * dim * ff
    # The router is counted apart and is not FFN work; the dense model has none.
    assert meat["router_macs_per_token"] > 0 and dense["router_macs_per_token"] == 0
    layer_macs = quick_results["layer"]["macs_per_token"]
    assert layer_macs["moe"] == layer_macs["dense"] and layer_macs["moe_router"] > 0


def test_cuda_profile_counts_each_kernel_once():
    """Kineto's averages hold a kernel as its own CUDA event and again in its launching op's device time."""
    from types import SimpleNamespace

    from torch.autograd import DeviceType

    def event(key, device_type, device_us=0.0, cpu_us=0.0, count=2, annotation=False):
        return SimpleNamespace(
            key=key,
            device_type=device_type,
            self_device_time_total=device_us,
            self_cpu_time_total=cpu_us,
            count=count,
            is_user_annotation=annotation,
        )

    events = [
        event("aten::mm", DeviceType.CPU, device_us=600.0, cpu_us=40.0),
        event("aten::add", DeviceType.CPU, device_us=200.0, cpu_us=20.0),
        event("Optimizer.step#AdamW.step", DeviceType.CPU, device_us=200.0, cpu_us=10.0, annotation=True),
        event("sm90_xmma_gemm_f32", DeviceType.CUDA, device_us=600.0),
        event("vectorized_elementwise_kernel", DeviceType.CUDA, device_us=200.0),
        event("Optimizer.step#AdamW.step", DeviceType.CUDA, device_us=200.0, annotation=True),
    ]
    cuda = benchmark.summarize_profile(events, on_cuda=True, n_calls=2)
    assert cuda["total_ms"] == pytest.approx(0.4)  # (600 + 200) us over 2 calls, not 1.0 or 0.9
    assert [op["op"] for op in cuda["ops"]] == ["aten::mm", "aten::add"]
    assert cuda["ops"][0] == {"op": "aten::mm", "self_ms": pytest.approx(0.3), "calls": 1.0}
    cpu = benchmark.summarize_profile(events[:3], on_cuda=False, n_calls=2, top=1)
    assert cpu["total_ms"] == pytest.approx(0.035)
    assert cpu["ops"] == [{"op": "aten::mm", "self_ms": pytest.approx(0.02), "calls": 1.0}]


def test_ratio_interval_is_paired_by_repetition():
    # Both models slow down together in repetitions 2-3 (machine drift): every paired ratio is exactly 1.1,
    # so every bootstrap replicate of the ratio of medians is 1.1 too, however wide each model's own spread.
    denominator = [1.0, 1.0, 5.0, 5.0, 1.0]
    numerator = [1.1 * value for value in denominator]
    low, high = benchmark.ratio_interval(numerator, denominator)
    assert low == pytest.approx(1.1) and high == pytest.approx(1.1)
    # Unpaired noise widens it, around the ratio of medians.
    low, high = benchmark.ratio_interval([1.0, 1.3, 0.9, 1.2, 1.1], [1.0, 1.0, 1.1, 0.9, 1.0])
    assert low < 1.1 < high
    # It is an interval for the ratio of medians (2 / 2 = 1 here, stable under resampling), not for the median
    # of the per-repetition ratios (0.33 x 40, 2.0 x 30, 1.5 x 40: median 1.5).
    pairs = [(1.0, 3.0)] * 40 + [(2.0, 1.0)] * 30 + [(3.0, 2.0)] * 40
    numerator, denominator = zip(*pairs, strict=True)
    assert benchmark.ratio_interval(list(numerator), list(denominator)) == [1.0, 1.0]
    assert benchmark.ratio_interval([3.0], [2.0]) == [1.5, 1.5]
    with pytest.raises(ValueError, match="equal, non-empty"):
        benchmark.ratio_interval([1.0], [1.0, 2.0])


@pytest.mark.parametrize(
    "value,ci95,threshold,at_most,met,decided",
    [
        (1.05, [1.02, 1.08], 1.10, True, True, True),
        (1.09, [1.05, 1.14], 1.10, True, True, False),
        (1.12, [1.05, 1.14], 1.10, True, False, False),
        (1.20, [1.15, 1.25], 1.10, True, False, True),
        (30.0, [25.0, 35.0], 16.0, False, True, True),
        (17.0, [14.0, 20.0], 16.0, False, True, False),
        (10.0, [8.0, 12.0], 16.0, False, False, True),
    ],
)
def test_target_verdict_and_whether_its_interval_decides_it(value, ci95, threshold, at_most, met, decided):
    target = benchmark._target("t", value, ci95, threshold, at_most=at_most)
    assert (target["met"], target["decided"]) == (met, decided)
    assert target["threshold"] == f"{'<=' if at_most else '>='} {threshold}"


@pytest.mark.parametrize("top_k,n_shared", [(1, 0), (2, 0), (3, 1)])
def test_flop_match_holds_for_other_routings_and_a_skewed_router(top_k, n_shared):
    settings = benchmark.quick_settings(moe=dict(n_experts=4, top_k=top_k, n_shared_experts=n_shared))
    meat = benchmark.build_policy("meat", settings)
    dense = benchmark.build_policy("dense_act", settings)
    assert dense.config.dim_feedforward == settings.transformer_dims["dim_feedforward"] * (top_k + n_shared)
    for moe in meat.moe_modules():  # almost every token to experts 0.. top_k-1: counts must not change
        moe.expert_bias.copy_(torch.tensor([30.0, 20.0, 10.0, 0.0]))
    meat_macs, dense_macs = benchmark.policy_ffn_macs(meat), benchmark.policy_ffn_macs(dense)
    assert meat_macs["per_layer"] == dense_macs["per_layer"]
    assert len(meat_macs["per_layer"]) == 3  # VAE encoder, encoder, decoder: one layer each


def test_cli_main_writes_json_and_markdown(tmp_path, capsys):
    output = tmp_path / "out" / "bench.json"
    assert benchmark.main(["--quick", "--no-progress", "--profile", "--output", str(output)]) == 0
    results = json.loads(output.read_text())
    check_model_entries(results, repetitions=2)
    assert "layer" in results and results["targets"]
    # --profile: op tables for MEAT and the dense ACT (chunk + training step) and for both layers.
    assert set(results["profile"]) == {"meat", "dense_act"}
    assert results["profile"]["meat"]["train_step"]["ops"][0]["self_ms"] > 0
    assert set(results["layer"]["profile"]) == {
        f"{layer}_{mode}" for layer in ("moe", "dense") for mode in ("inference", "forward_backward")
    }
    markdown = output.with_suffix(".md").read_text()
    assert (
        "| Dense ACT (FLOP-matched) |" in markdown
        and "MoE / dense" in markdown
        and "| meat chunk |" in markdown
    )
    assert "| MEAT |" in capsys.readouterr().out


def test_cli_layer_only_and_flags(tmp_path):
    output = tmp_path / "layer.json"
    argv = ["--quick", "--layer", "--layer-batches", "1", "3", "--layer-repetitions", "3", "--no-progress"]
    assert benchmark.main([*argv, "--output", str(output), "--markdown", str(tmp_path / "layer.md")]) == 0
    results = json.loads(output.read_text())
    assert "models" not in results
    assert sorted({case["batch"] for case in results["layer"]["cases"]}) == [1, 3]
    assert all(case["moe_ms"]["n"] == 3 for case in results["layer"]["cases"])
    assert (tmp_path / "layer.md").exists()


@pytest.mark.parametrize("device", ["tpu", "cuda:x", "meta"])
def test_unknown_device_is_refused_with_the_allowed_values(device):
    with pytest.raises(ValueError, match=r"device must be cpu, cuda or cuda:N"):
        benchmark.BenchmarkSettings(device=device)


def test_cuda_without_a_gpu_is_refused_at_the_command_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    output = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exit_info:
        benchmark.main(["--quick", "--device", "cuda", "--output", str(output)])
    assert exit_info.value.code == 2
    assert "device 'cuda': CUDA is not available" in capsys.readouterr().err
    assert not output.exists()


def test_cuda_index_beyond_the_visible_devices_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match=r"device 'cuda:3': there are only 1 CUDA device"):
        benchmark.BenchmarkSettings(device="cuda:3")
    assert benchmark.BenchmarkSettings(device="cuda:0").device == "cuda:0"


class _TouchesFreshMemory(torch.nn.Module):
    """Maps 16 MiB of fresh anonymous memory per call and writes one byte per page: one fault per page.

    (A large tensor would not do: after earlier tests glibc may serve it from already-resident heap.)
    """

    SIZE = 16 * 2**20

    def forward(self, x):
        with mmap.mmap(-1, self.SIZE) as fresh:
            fresh.madvise(mmap.MADV_NOHUGEPAGE)  # one fault per base page even where THP is "always"
            for offset in range(0, self.SIZE, mmap.PAGESIZE):
                fresh[offset] = 1
        return x


def test_layer_timing_counts_the_page_faults_of_each_layer():
    x = torch.zeros(2, 1, 4)  # (S, B, D)
    layers = {"fresh_memory": _TouchesFreshMemory(), "identity": torch.nn.Identity()}
    times, faults = benchmark._time_layers_interleaved(
        layers, x, torch.zeros_like(x), "inference", repetitions=3, device=torch.device("cpu")
    )
    assert all(len(times[name]) == len(faults[name]) == 3 for name in layers)
    assert min(faults["fresh_memory"]) >= _TouchesFreshMemory.SIZE // mmap.PAGESIZE
    assert min(faults["fresh_memory"]) > 10 * max(faults["identity"]), faults


def test_page_fault_medians_reach_the_right_figures(monkeypatch):
    """Each figure's fault count comes from its own calls: chunk calls count 3, training steps 5, layers 7."""
    timed = benchmark.time_and_count_faults

    def fake_faults(fn, device):
        seconds, _ = timed(fn, device)
        return seconds, {"chunk": 3, "train_step": 5}.get(getattr(fn, "__name__", ""), 7)

    monkeypatch.setattr(benchmark, "time_and_count_faults", fake_faults)
    results = benchmark.run_benchmark(benchmark.quick_settings(models=("meat", "act"), layer_batches=(1,)))
    for model in results["models"].values():
        assert (model["chunk_page_faults"], model["train_step_page_faults"]) == (3.0, 5.0)
    for case in results["layer"]["cases"]:
        assert (case["moe_page_faults"], case["dense_page_faults"]) == (7.0, 7.0)


@pytest.mark.parametrize("warmup", [0, 2])
def test_warm_up_runs_untimed_select_action_episodes(warmup):
    settings = benchmark.quick_settings(models=("act",))
    policy = benchmark.build_policy("act", settings)
    bench = benchmark.PolicyBench("act", policy, benchmark.make_inputs(settings, 1, 1), settings)
    memory_measured_before_each_call = []

    def select_action(batch):
        memory_measured_before_each_call.append(bool(bench.memory))
        return torch.zeros(1, settings.action_dim)

    policy.select_action = select_action
    bench.warm_up(warmup, select_steps=3)
    assert memory_measured_before_each_call == [True] * (3 * warmup)  # after the memory figures, not in them


def _cuda_backend_flags() -> tuple[bool, bool]:
    return torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32


@pytest.fixture
def pytorch_cuda_defaults():
    """The flags at PyTorch's defaults (both off) for the test, whatever ran before; restored after."""
    saved = _cuda_backend_flags()
    torch.backends.cudnn.benchmark = torch.backends.cuda.matmul.allow_tf32 = False
    yield
    torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32 = saved


def test_cuda_backends_are_the_flags_lerobot_train_and_eval_set(pytorch_cuda_defaults):
    """TF32 matmuls and cuDNN autotuning on CUDA, as LeRobot's scripts set them; restored afterwards."""
    from importlib.util import find_spec
    from pathlib import Path

    for script in ("lerobot_train", "lerobot_eval"):
        source = Path(find_spec(f"lerobot.scripts.{script}").origin).read_text()
        assert "torch.backends.cudnn.benchmark = True" in source, script
        assert "torch.backends.cuda.matmul.allow_tf32 = True" in source, script
    before = _cuda_backend_flags()
    with benchmark.lerobot_cuda_backends(torch.device("cuda"), enabled=True):
        assert _cuda_backend_flags() == (True, True)
    assert _cuda_backend_flags() == before
    with pytest.raises(RuntimeError), benchmark.lerobot_cuda_backends(torch.device("cuda:0"), enabled=True):
        raise RuntimeError("a failed run still restores the flags")
    assert _cuda_backend_flags() == before
    for device, enabled in (("cuda", False), ("cpu", True)):
        with benchmark.lerobot_cuda_backends(torch.device(device), enabled):
            assert _cuda_backend_flags() == before


@pytest.mark.parametrize("enabled", [True, False])
def test_run_benchmark_measures_inside_the_cuda_backends(monkeypatch, enabled):
    """The whole run, environment record included, happens inside `lerobot_cuda_backends(device, setting)`."""
    calls, inside = [], []
    real_environment = benchmark.environment

    @contextlib.contextmanager
    def recording_backends(device, flags_enabled):
        calls.append((device, flags_enabled))
        inside.append(True)
        yield
        inside.append(False)

    def recording_environment(settings):
        assert inside == [True], "environment() ran outside the CUDA backend flags"
        return real_environment(settings)

    monkeypatch.setattr(benchmark, "lerobot_cuda_backends", recording_backends)
    monkeypatch.setattr(benchmark, "environment", recording_environment)
    monkeypatch.setattr(benchmark, "benchmark_moe_layer", lambda settings: {"cases": []})
    settings = benchmark.quick_settings(run_policies=False, lerobot_cuda_flags=enabled)
    benchmark.run_benchmark(settings)
    assert calls == [(torch.device("cpu"), enabled)] and inside == [True, False]


def test_cli_can_keep_pytorchs_cuda_defaults():
    parse = benchmark._parser().parse_args
    assert benchmark.settings_from_args(parse(["--quick"])).lerobot_cuda_flags is True
    assert (
        benchmark.settings_from_args(parse(["--quick", "--no-lerobot-cuda-flags"])).lerobot_cuda_flags
        is False
    )


def test_memory_baselines_exclude_what_meats_last_forward_left(monkeypatch):
    """MEAT keeps each MoE layer's last RoutingDecision (layer inputs included) until its next forward, which
    drops it first; a memory measurement must not count it in its baseline."""
    settings = benchmark.quick_settings(models=("meat",))
    policy = benchmark.build_policy("meat", settings)
    bench = benchmark.PolicyBench("meat", policy, benchmark.make_inputs(settings, 1, 1), settings)
    held_at_entry = []

    class RecordingPeakMemory(benchmark.PeakMemory):
        def __enter__(self):
            held_at_entry.append(sum(moe.last_routing is not None for moe in policy.moe_modules()))
            return super().__enter__()

    monkeypatch.setattr(benchmark, "PeakMemory", RecordingPeakMemory)
    bench.warm_up(1, select_steps=1)
    assert held_at_entry == [0, 0]  # inference, then training
    assert any(moe.last_routing is not None for moe in policy.moe_modules())  # the records do exist
