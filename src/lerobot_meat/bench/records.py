"""The benchmark's results as typed records, and their JSON layout.

The field names are the JSON keys: `to_dict` writes a run with the same keys as the raw runs kept under
docs/benchmark_runs/, so old and new runs compare key for key. Optional parts (profiles, the CUDA details of
the environment) are left out of the JSON when they were not measured, as those files have them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from lerobot_meat.bench.settings import BenchmarkSettings

Interval = tuple[float, float]


@dataclass(frozen=True)
class TimingSummary:
    """Median and spread of one figure's repetitions, in milliseconds; `samples` in run order."""

    median: float
    mean: float
    min: float
    max: float
    q25: float
    q75: float
    n: int
    samples: list[float]


@dataclass(frozen=True)
class MemoryFigures:
    """Memory of one model, in MB (2**20 bytes).

    Attributes:
        source: "cuda_max_memory_allocated" (exact) or "cpu_rss" (sampled process RSS).
        weights_mb / optimizer_state_mb: parameters + buffers, and AdamW's state after its first step.
        inference_transient_mb / train_transient_mb: peak growth during one chunk call / one training step
            (gradients are allocated during the step, so they are in the training transient).
        inference_peak_mb / train_peak_mb: weights (+ optimizer state) + the transient.
    """

    source: str
    weights_mb: float
    optimizer_state_mb: float
    inference_transient_mb: float
    inference_peak_mb: float
    train_transient_mb: float
    train_peak_mb: float


@dataclass(frozen=True)
class ModelResult:
    """Everything measured and counted for one model.

    The FFN / router MAC counts are None for Diffusion Policy, which has no transformer FFN. Page faults are
    medians per call of the host's minor page faults (`measure.time_and_count_faults`).
    """

    label: str
    policy_class: str
    config: dict[str, Any]
    params_total: int
    params_active_per_token: int
    ffn_macs_per_token_per_layer: list[float] | None
    ffn_macs_per_token: float | None
    router_macs_per_token: float | None
    chunk_gflops: float
    chunk_length: int
    chunk_latency_ms: TimingSummary
    select_action_ms_per_step: TimingSummary
    select_action_max_step_ms: TimingSummary
    control_rate_hz: float
    train_step_ms: TimingSummary
    chunk_page_faults: float
    train_step_page_faults: float
    memory: MemoryFigures


@dataclass(frozen=True)
class PairRatios:
    """Model a / model b: the timed figures as ratios of medians, the sizes as plain ratios."""

    chunk_latency: float
    select_action_per_step: float
    train_step: float
    params_total: float
    params_active_per_token: float
    chunk_gflops: float
    train_peak_memory: float


@dataclass(frozen=True)
class PairIntervals:
    """Paired-bootstrap 95% intervals of the timed ratios of `PairRatios` (`stats.ratio_interval`)."""

    chunk_latency: Interval
    select_action_per_step: Interval
    train_step: Interval


@dataclass(frozen=True)
class SequenceLengths:
    """Tokens per sample of MEAT's transformer stacks, read off its last routing (None without MEAT)."""

    encoder: int | None
    decoder: int | None


@dataclass(frozen=True)
class OpTime:
    op: str
    self_ms: float
    calls: float


@dataclass(frozen=True)
class ProfileTable:
    """torch.profiler's summary of some calls, per call: the total and the ops with the most self time."""

    total_ms: float
    ops: list[OpTime]


@dataclass(frozen=True)
class PolicyProfile:
    chunk: ProfileTable
    train_step: ProfileTable


@dataclass(frozen=True)
class PolicyResults:
    """The policy benchmark: per model results, and ratios for the pairs whose two models were run.

    Attributes:
        models / select_action_steps: by model name (`settings.MODEL_NAMES`).
        ratios / ratio_ci95: by pair name, e.g. "meat/dense_act" (`policies.RATIO_PAIRS`).
        profile: op tables of `settings.profile_models` when profiling was asked for.
    """

    models: dict[str, ModelResult]
    ratios: dict[str, PairRatios]
    ratio_ci95: dict[str, PairIntervals]
    tokens: SequenceLengths
    select_action_steps: dict[str, int]
    profile: dict[str, PolicyProfile] | None = None

    def to_dict(self) -> dict[str, Any]:
        return _asdict_without(self, "profile")


@dataclass(frozen=True)
class LayerDims:
    dim_model: int
    dim_feedforward: int
    n_experts: int
    top_k: int
    n_shared_experts: int
    dense_feedforward: int


@dataclass(frozen=True)
class LayerMacs:
    """Counted multiply-accumulates per token: the MoE's experts, its router, the dense FFN."""

    moe: float
    moe_router: float
    dense: float


@dataclass(frozen=True)
class LayerCase:
    """One (batch, stack, mode) case of the layer micro-benchmark.

    `ratio` is MoE / dense of the medians, `ratio_of_min` of the fastest calls (contention from other
    processes only adds time, so it is a second, less noisy estimate); page faults are medians per call.
    """

    batch: int
    stack: str
    tokens: int
    mode: str
    moe_ms: TimingSummary
    dense_ms: TimingSummary
    ratio: float
    ratio_ci95: Interval
    ratio_of_min: float
    moe_page_faults: float
    dense_page_faults: float


@dataclass(frozen=True)
class LayerProfile:
    moe_inference: ProfileTable
    dense_inference: ProfileTable
    moe_forward_backward: ProfileTable
    dense_forward_backward: ProfileTable


@dataclass(frozen=True)
class LayerResults:
    dims: LayerDims
    macs_per_token: LayerMacs
    cases: list[LayerCase]
    profile: LayerProfile | None = None

    def to_dict(self) -> dict[str, Any]:
        return _asdict_without(self, "profile")


@dataclass(frozen=True)
class CudaEnvironment:
    """The GPU and the backend flags the run had (`run.lerobot_cuda_backends`)."""

    gpu: str
    cuda: str | None
    tf32_matmul: bool
    cudnn_tf32: bool
    cudnn_benchmark: bool


@dataclass(frozen=True)
class Environment:
    """What the numbers were measured on; load averages because other processes share the CPU."""

    python: str
    torch: str
    lerobot: str
    platform: str
    cpu: str
    cpu_count: int | None
    torch_threads: int
    total_memory_gb: float
    device: str
    load_average_start: list[float]
    load_average_end: list[float] | None = None
    process_peak_rss_mb: float | None = None
    cuda_details: CudaEnvironment | None = None

    def to_dict(self) -> dict[str, Any]:
        # The CUDA details sit at the top level of the JSON, and only on CUDA runs.
        values = _asdict_without(self)
        del values["cuda_details"]
        if self.cuda_details is not None:
            values |= dataclasses.asdict(self.cuda_details)
        return values


@dataclass(frozen=True)
class TargetVerdict:
    """One performance target against its measured ratio.

    Attributes:
        threshold: e.g. "<= 1.1".
        met: the measured value is on the right side of the threshold.
        decided: the whole 95% interval is on one side, so the verdict does not hinge on this run's noise.
    """

    target: str
    value: float
    ci95: Interval
    threshold: str
    met: bool
    decided: bool


@dataclass(frozen=True)
class BenchmarkRun:
    """A whole run: its settings and environment, and the parts that were run (None for the others)."""

    settings: BenchmarkSettings
    environment: Environment
    policies: PolicyResults | None
    layer: LayerResults | None
    wall_time_s: float

    def to_dict(self, targets: list[TargetVerdict] | None = None) -> dict[str, Any]:
        """The JSON layout: the policy results at the top level, then "layer", "targets", "wall_time_s"."""
        values: dict[str, Any] = {
            "settings": dataclasses.asdict(self.settings),
            "environment": self.environment.to_dict(),
        }
        if self.policies is not None:
            values |= self.policies.to_dict()
        if self.layer is not None:
            values["layer"] = self.layer.to_dict()
        if targets is not None:
            values["targets"] = [dataclasses.asdict(target) for target in targets]
        values["wall_time_s"] = self.wall_time_s
        return values


def _asdict_without(record: Any, *optional: str) -> dict[str, Any]:
    """`dataclasses.asdict(record)` without the `optional` fields that are None."""
    values = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
    return {name: _plain(value) for name, value in values.items() if not (name in optional and value is None)}


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return value.to_dict() if hasattr(value, "to_dict") else dataclasses.asdict(value)
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain(item) for item in value]
    return value
