"""Speed and cost benchmark: MEAT against ACT, a FLOP-matched dense ACT and LeRobot's Diffusion Policy.

Everything runs in one process on the same inputs. Measurements are interleaved: every repetition visits
every model (in a rotating order) before the next repetition starts, so a slow drift of the machine (another
process, thermal throttling) hits all models alike instead of biasing whichever model ran last. Each figure
is the median over the repetitions, with min / max / quartiles as its spread; every timed ratio also gets a
paired-bootstrap 95% interval over the repetitions (`ratio_interval`).

Models (all with the same cameras, state and action sizes):
    meat       MEATConfig defaults = the paper's Table 11 (dim 512, ff 3200, 4 enc / 7 dec layers,
               4 experts, top-2, one shared expert, MoE in every transformer stack).
    act        ACT with the paper's dims (n_decoder_layers=7, dim_feedforward=3200).
    dense_act  ACT whose FFNs are dim_feedforward = 3200 * (top_k + n_shared_experts) wide: the same FFN
               multiply-accumulates per token as MEAT's active experts (counted, see `count_ffn_macs`).
    diffusion  LeRobot's DiffusionPolicy with its defaults (100 DDPM steps, U-Net down_dims 512/1024/2048).

Figures: `predict_action_chunk` latency at batch 1, `select_action` as deployed (ACT family: temporal
ensembling with a query every step; Diffusion: its own action queue), a training step (forward + backward
+ AdamW step) at a configurable batch, peak memory, parameter counts and counted FLOPs.

`benchmark_moe_layer` is the layer micro-benchmark: one `SparseMoE` against the dense FFN with the same
active FLOPs, at the ALOHA token counts, inference and forward + backward.

CLI: `lerobot-meat-bench` (or `python -m lerobot_meat.benchmark`), see `main`.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import dataclasses
import json
import math
import os
import platform
import resource
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import torch
import torch.nn.functional as F
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE
from torch import Tensor, nn
from torch.autograd import DeviceType
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode
from tqdm.auto import tqdm

from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.modeling_meat import MEATPolicy, parameter_counts
from lerobot_meat.moe import FeedForward, SparseMoE

MODEL_NAMES = ("meat", "act", "dense_act", "diffusion")
MODEL_LABELS = {
    "meat": "MEAT",
    "act": "ACT",
    "dense_act": "Dense ACT (FLOP-matched)",
    "diffusion": "Diffusion Policy",
}
ACT_FAMILY = ("meat", "act", "dense_act")
# Every model entry of the JSON output has these keys (FFN / router figures are None for Diffusion, which has
# no transformer FFN).
MODEL_FIELDS = (
    "label",
    "policy_class",
    "config",
    "params_total",
    "params_active_per_token",
    "ffn_macs_per_token_per_layer",
    "ffn_macs_per_token",
    "router_macs_per_token",
    "chunk_gflops",
    "chunk_length",
    "chunk_latency_ms",
    "select_action_ms_per_step",
    "select_action_max_step_ms",
    "control_rate_hz",
    "train_step_ms",
    "chunk_page_faults",
    "train_step_page_faults",
    "memory",
)
STAT_FIELDS = ("median", "mean", "min", "max", "q25", "q75", "n", "samples")
MEMORY_FIELDS = (
    "source",
    "weights_mb",
    "optimizer_state_mb",
    "inference_transient_mb",
    "inference_peak_mb",
    "train_transient_mb",
    "train_peak_mb",
)
RATIO_PAIRS = {
    "meat/act": ("meat", "act"),
    "meat/dense_act": ("meat", "dense_act"),
    "diffusion/meat": ("diffusion", "meat"),
}
# Ratio name -> model field, for the timed figures (ratios of medians, with a bootstrap interval).
TIMED_RATIO_FIGURES = {
    "chunk_latency": "chunk_latency_ms",
    "select_action_per_step": "select_action_ms_per_step",
    "train_step": "train_step_ms",
}
TEMPORAL_ENSEMBLE_COEFF = 0.01  # ACT's original value, also the paper's deployment setting

# The paper's Table 11 dims are MEATConfig's defaults; ACT and the dense baseline get the same values
# (ACTConfig's own default n_decoder_layers is 1).
_MEAT_DEFAULTS = MEATConfig.__dataclass_fields__
PAPER_TRANSFORMER_DIMS: dict[str, Any] = {
    name: _MEAT_DEFAULTS[name].default
    for name in ("dim_model", "n_heads", "dim_feedforward", "n_encoder_layers", "n_decoder_layers",
                 "n_vae_encoder_layers", "latent_dim")
}  # fmt: skip
PAPER_MOE: dict[str, Any] = {
    name: _MEAT_DEFAULTS[name].default for name in ("n_experts", "top_k", "n_shared_experts")
}
# --quick: tiny dims so the whole benchmark runs in seconds (smoke tests, not figures).
QUICK_TRANSFORMER_DIMS: dict[str, Any] = dict(
    dim_model=32,
    n_heads=2,
    dim_feedforward=64,
    n_encoder_layers=1,
    n_decoder_layers=1,
    n_vae_encoder_layers=1,
    latent_dim=8,
)
QUICK_DIFFUSION: dict[str, Any] = dict(
    down_dims=(16, 32), diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8, num_inference_steps=3
)


@dataclass
class BenchmarkSettings:
    """What to benchmark and how. `quick_settings()` gives the tiny smoke-test variant.

    Attributes:
        device: "cpu" or "cuda" (or "cuda:N").
        image_size: (H, W) of every camera image.
        cameras: camera names; each becomes the feature `observation.images.<name>`.
        state_dim / action_dim: sizes of `observation.state` and `action`.
        chunk_size: ACT-family action chunk length.
        batch_size: batch of the training step (inference is always batch 1, as deployed).
        repetitions: timed repetitions per figure and model (interleaved across models).
        warmup: untimed chunk calls, training steps and `select_action` episodes of each model before timing
            (one more chunk call and training step, instrumented for FLOPs / memory, always run).
        act_select_steps: consecutive `select_action` calls per repetition for the ACT family (each one
            queries the model and updates the temporal ensemble, so every step costs the same).
        diffusion_select_cycles: Diffusion queries once per n_action_steps calls; each repetition times this
            many whole queue cycles, so the per-step mean is its exact amortized cost.
        layer_repetitions: timed repetitions of the layer micro-benchmark.
        layer_batches: batch sizes of the layer micro-benchmark (tokens = 100 * batch decoder, 302 * batch
            encoder); None = batch 1 (inference as deployed) and `batch_size` (training).
        optimizer: AdamW implementation for every model: "fused", "foreach" or "for-loop" (LeRobot's default
            on CPU is the for-loop one; fused is what one would use for speed on both CPU and CUDA).
        threads: torch.set_num_threads value; None keeps PyTorch's default.
        models: which of MODEL_NAMES to run.
        transformer_dims / moe / diffusion_overrides: model dims (paper values unless --quick).
        layer_dims: (dim_model, dim_feedforward) of the layer micro-benchmark.
        run_policies / run_layer: which parts to run.
        quick: tiny dims (recorded in the output so nobody mistakes smoke numbers for figures).
        seed: seeds the weights and the inputs.
        progress: show a tqdm progress bar.
        profile: after timing, run torch.profiler over one chunk and one training step of each model in
            `profile_models`, and over the MoE / dense layers at batch-1 decoder tokens; op tables go in the
            output (where the time goes, e.g. why a ratio target is missed).
        profile_models: the models `profile` covers (Diffusion's 100-step chunk is slow to profile).
        lerobot_cuda_flags: on CUDA, run with the backend flags lerobot-train and lerobot-eval set
            (`torch.backends.cudnn.benchmark` and TF32 matmuls), so the figures are those of a real run;
            False keeps PyTorch's defaults (full-fp32 matmuls, no cuDNN autotuning). No effect on the CPU.
    """

    device: str = "cpu"
    image_size: tuple[int, int] = (480, 640)
    cameras: tuple[str, ...] = ("top",)
    state_dim: int = 14
    action_dim: int = 14
    chunk_size: int = 100
    batch_size: int = 2
    repetitions: int = 5
    warmup: int = 1
    act_select_steps: int = 4
    diffusion_select_cycles: int = 1
    layer_repetitions: int = 20
    layer_batches: tuple[int, ...] | None = None
    optimizer: str = "fused"
    threads: int | None = None
    models: tuple[str, ...] = MODEL_NAMES
    transformer_dims: dict[str, Any] = field(default_factory=lambda: dict(PAPER_TRANSFORMER_DIMS))
    moe: dict[str, Any] = field(default_factory=lambda: dict(PAPER_MOE))
    diffusion_overrides: dict[str, Any] = field(default_factory=dict)
    layer_dims: tuple[int, int] = (512, 3200)
    run_policies: bool = True
    run_layer: bool = True
    quick: bool = False
    seed: int = 0
    progress: bool = True
    profile: bool = False
    profile_models: tuple[str, ...] = ("meat", "dense_act")
    lerobot_cuda_flags: bool = True

    def __post_init__(self) -> None:
        self._check_device()
        unknown = [name for name in self.models if name not in MODEL_NAMES]
        if unknown or not self.models:
            raise ValueError(f"models must be a non-empty subset of {MODEL_NAMES}, got {list(self.models)}")
        if self.optimizer not in ("fused", "foreach", "for-loop"):
            raise ValueError(f"optimizer must be fused, foreach or for-loop, got {self.optimizer!r}")
        if self.repetitions < 1 or self.layer_repetitions < 1 or self.batch_size < 1 or self.warmup < 0:
            raise ValueError("repetitions, layer_repetitions and batch_size must be >= 1, warmup >= 0")

    def _check_device(self) -> None:
        # Fail here, not minutes later inside model construction (LeRobot's configs would even fall back to
        # the CPU with a warning, and the timings would silently be CPU timings).
        allowed = f"device must be cpu, cuda or cuda:N, got {self.device!r}"
        try:
            device = torch.device(self.device)
        except RuntimeError as error:
            raise ValueError(allowed) from error
        if device.type not in ("cpu", "cuda"):
            raise ValueError(allowed)
        if device.type == "cuda":
            if not torch.cuda.is_available():
                raise ValueError(f"device {self.device!r}: CUDA is not available here; use --device cpu")
            if device.index is not None and device.index >= torch.cuda.device_count():
                raise ValueError(
                    f"device {self.device!r}: there are only {torch.cuda.device_count()} CUDA device(s)"
                )

    @property
    def camera_keys(self) -> list[str]:
        return [f"observation.images.{name}" for name in self.cameras]


def quick_settings(**overrides: Any) -> BenchmarkSettings:
    """Tiny dims, few repetitions: exercises every code path in seconds. Numbers are meaningless."""
    values: dict[str, Any] = dict(
        image_size=(32, 32),
        chunk_size=10,
        batch_size=2,
        repetitions=2,
        warmup=0,
        act_select_steps=2,
        layer_repetitions=2,
        transformer_dims=dict(QUICK_TRANSFORMER_DIMS),
        diffusion_overrides=dict(QUICK_DIFFUSION),
        layer_dims=(32, 64),
        quick=True,
        progress=False,
        # Tiny ops gain nothing from a second thread, and OpenMP threads that must wait for a core another
        # process holds make a smoke run several times slower.
        threads=1,
    )
    values.update(overrides)
    return BenchmarkSettings(**values)


# ----------------------------------------------------------------------------------------------------------
# Timing and memory primitives
# ----------------------------------------------------------------------------------------------------------


def _synchronize(device: torch.device) -> None:
    # CUDA kernels are asynchronous: without this a timer measures the launch, not the work.
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn: Callable[[], Any], device: torch.device) -> float:
    """Wall-clock seconds of `fn()`, with the device synchronized before and after."""
    _synchronize(device)
    start = time.perf_counter()
    fn()
    _synchronize(device)
    return time.perf_counter() - start


def time_and_count_faults(fn: Callable[[], Any], device: torch.device) -> tuple[float, int]:
    """`time_call(fn, device)` and the process's minor (host) page faults during it (getrusage).

    A minor fault is the first touch of a page newly obtained from the OS: a fresh mmap, or heap regrown after
    glibc trimmed it. How many a call pays depends on the process's allocation history as well as on the
    model, and their kernel time (about 3 µs each on the 2-core VM) lands inside whichever op touches the
    page. Host memory only: on CUDA the count says nothing about device memory.
    """
    faults_before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    seconds = time_call(fn, device)
    return seconds, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_before


def summarize(seconds: list[float]) -> dict[str, Any]:
    """Median and spread of a list of durations, in milliseconds."""
    ms = sorted(s * 1e3 for s in seconds)
    quartiles = statistics.quantiles(ms, n=4, method="inclusive") if len(ms) > 1 else [ms[0]] * 3
    return {
        "median": statistics.median(ms),
        "mean": statistics.fmean(ms),
        "min": ms[0],
        "max": ms[-1],
        "q25": quartiles[0],
        "q75": quartiles[2],
        "n": len(ms),
        "samples": [s * 1e3 for s in seconds],  # in run order
    }


def ratio_interval(
    numerator_samples: list[float], denominator_samples: list[float], n_boot: int = 2000, seed: int = 0
) -> list[float]:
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
    return [float(low), float(high)]


def profile_ops(
    fn: Callable[[], Any], device: torch.device, n_calls: int = 1, top: int = 12
) -> dict[str, Any]:
    """torch.profiler over `n_calls` calls of `fn`: the ops with the most self time, per call.

    Returns:
        {"total_ms": per call, "ops": [{"op", "self_ms", "calls"}] most expensive first}. On CPU the times
        are host self times; on CUDA kernel times, each kernel counted once (`summarize_profile`).
    """
    activities = [ProfilerActivity.CPU]
    if device.type == "cuda":
        activities.append(ProfilerActivity.CUDA)
    with profile(activities=activities) as prof:
        for _ in range(n_calls):
            fn()
        _synchronize(device)
    return summarize_profile(prof.key_averages(), on_cuda=device.type == "cuda", n_calls=n_calls, top=top)


def summarize_profile(
    events: Iterable[Any], on_cuda: bool, n_calls: int = 1, top: int = 12
) -> dict[str, Any]:
    """`profile_ops`'s summary of torch.profiler's `key_averages()`: total and top ops, per call.

    On CUDA, Kineto lists each kernel twice: as its own CUDA event and inside the self device time of the op
    that launched it (user annotations such as the optimizer step add it once more). The total counts the
    kernels once; the table lists ops (CPU events), each with the kernel time it launched.
    """
    events = list(events)
    if on_cuda:
        total_us = sum(
            e.self_device_time_total
            for e in events
            if e.device_type == DeviceType.CUDA and not e.is_user_annotation
        )
        ops = [e for e in events if e.device_type == DeviceType.CPU and not e.is_user_annotation]

        def self_us(event: Any) -> float:
            return event.self_device_time_total
    else:
        total_us = sum(e.self_cpu_time_total for e in events)
        ops = events

        def self_us(event: Any) -> float:
            return event.self_cpu_time_total

    ops = sorted(ops, key=self_us, reverse=True)
    return {
        "total_ms": total_us / n_calls / 1e3,
        "ops": [
            {"op": e.key, "self_ms": self_us(e) / n_calls / 1e3, "calls": e.count / n_calls}
            for e in ops[:top]
            if self_us(e) > 0
        ],
    }


def _release_free_heap() -> None:
    """Give freed heap memory back to the OS (glibc), so the next RSS growth reflects new allocations."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


class PeakMemory:
    """Peak memory growth above the level at entry, for the code inside the `with` block.

    On CUDA this is exact: `torch.cuda.max_memory_allocated` minus the allocation at entry. On CPU it is the
    process RSS, sampled by a background thread every `interval_s` (the allocator gives no peak figure); freed
    heap is trimmed first so that reused, already-resident memory does not hide growth.
    """

    def __init__(self, device: torch.device, interval_s: float = 0.002):
        self.device = device
        self.interval_s = interval_s
        self.peak_bytes = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._base = 0
        self._max = 0
        self._process = psutil.Process()

    @property
    def source(self) -> str:
        return "cuda_max_memory_allocated" if self.device.type == "cuda" else "cpu_rss"

    def _rss(self) -> int:
        return self._process.memory_info().rss

    def _sample(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._max = max(self._max, self._rss())

    def __enter__(self) -> PeakMemory:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self._base = torch.cuda.memory_allocated(self.device)
            torch.cuda.reset_peak_memory_stats(self.device)
        else:
            _release_free_heap()
            self._base = self._max = self._rss()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self.peak_bytes = torch.cuda.max_memory_allocated(self.device) - self._base
        else:
            self._stop.set()
            assert self._thread is not None
            self._thread.join()
            self._max = max(self._max, self._rss())
            self.peak_bytes = max(self._max - self._base, 0)


def _tensor_bytes(tensors: Iterator[Tensor]) -> int:
    return sum(t.numel() * t.element_size() for t in tensors)


def _mb(n_bytes: float) -> float:
    return n_bytes / 2**20


# ----------------------------------------------------------------------------------------------------------
# Models and inputs
# ----------------------------------------------------------------------------------------------------------


def _features(settings: BenchmarkSettings) -> dict[str, Any]:
    height, width = settings.image_size
    inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, height, width)) for key in settings.camera_keys}
    inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, (settings.state_dim,))
    return {
        "input_features": inputs,
        "output_features": {ACTION: PolicyFeature(FeatureType.ACTION, (settings.action_dim,))},
    }


def dense_feedforward_dim(settings: BenchmarkSettings) -> int:
    """FFN width of the FLOP-matched dense ACT: one dense FFN doing the work of MEAT's active experts."""
    moe = settings.moe
    return settings.transformer_dims["dim_feedforward"] * (moe["top_k"] + moe["n_shared_experts"])


def build_policy(name: str, settings: BenchmarkSettings) -> PreTrainedPolicy:
    """One benchmark model, freshly initialized (seeded), in eval mode on `settings.device`."""
    common = dict(
        **_features(settings),
        device=settings.device,
        # No downloads here (offline); the weights' values do not change the speed.
        pretrained_backbone_weights=None,
    )
    act_common = dict(
        common,
        **settings.transformer_dims,
        chunk_size=settings.chunk_size,
        # As deployed in the paper: a query every step, actions averaged over overlapping chunks.
        n_action_steps=1,
        temporal_ensemble_coeff=TEMPORAL_ENSEMBLE_COEFF,
    )
    torch.manual_seed(settings.seed)
    if name == "meat":
        policy: PreTrainedPolicy = MEATPolicy(MEATConfig(**act_common, **settings.moe))
    elif name == "act":
        policy = ACTPolicy(ACTConfig(**act_common))
    elif name == "dense_act":
        policy = ACTPolicy(ACTConfig(**{**act_common, "dim_feedforward": dense_feedforward_dim(settings)}))
    elif name == "diffusion":
        policy = DiffusionPolicy(DiffusionConfig(**common, **settings.diffusion_overrides))
    else:
        raise ValueError(f"unknown model {name!r}")
    return policy.to(settings.device).eval()


def _config_summary(policy: PreTrainedPolicy) -> dict[str, Any]:
    config = policy.config
    if isinstance(config, DiffusionConfig):
        keys = ["down_dims", "n_obs_steps", "horizon", "n_action_steps", "num_train_timesteps"]
        summary = {key: getattr(config, key) for key in keys}
        summary["denoising_steps"] = policy.diffusion.num_inference_steps
        summary["vision_backbone"] = config.vision_backbone
        return summary
    keys = ["dim_model", "n_heads", "dim_feedforward", "n_encoder_layers", "n_decoder_layers"]
    keys += ["n_vae_encoder_layers", "chunk_size", "vision_backbone", "temporal_ensemble_coeff"]
    if isinstance(config, MEATConfig):
        keys += ["n_experts", "top_k", "n_shared_experts", "moe_layers"]
    return {key: getattr(config, key) for key in keys}


@dataclass
class BenchmarkInputs:
    """The same random observations and actions for every model.

    Attributes:
        observation: batch-1 observation, {camera: (1, 3, H, W), state: (1, S)}.
        diffusion_observation: the same, in Diffusion's stacked layout {state: (1, S),
            "observation.images": (1, n_cameras, 3, H, W)}, as its `select_action` builds it.
        act_batch: training batch for the ACT family, {camera: (B, 3, H, W), state: (B, S),
            action: (B, chunk, A), action_is_pad: (B, chunk)}.
        diffusion_batch: training batch for Diffusion, {camera: (B, n_obs, 3, H, W), state: (B, n_obs, S),
            action: (B, horizon, A), action_is_pad: (B, horizon)}: the newest frame is act_batch's frame.
    """

    observation: dict[str, Tensor]
    diffusion_observation: dict[str, Tensor]
    act_batch: dict[str, Tensor]
    diffusion_batch: dict[str, Tensor]


def make_inputs(settings: BenchmarkSettings, n_obs_steps: int, horizon: int) -> BenchmarkInputs:
    """Seeded random images in [0, 1], states and actions, on `settings.device` (see `BenchmarkInputs`).

    n_obs_steps / horizon are Diffusion's observation history and action horizon; the ACT family uses the
    newest frame and the first `chunk_size` actions of the same tensors.
    """
    device = torch.device(settings.device)
    generator = torch.Generator().manual_seed(settings.seed)
    batch, (height, width) = settings.batch_size, settings.image_size
    steps = max(n_obs_steps, 1)
    length = max(settings.chunk_size, horizon)
    frames = {
        key: torch.rand(batch, steps, 3, height, width, generator=generator) for key in settings.camera_keys
    }
    states = torch.randn(batch, steps, settings.state_dim, generator=generator)
    actions = torch.randn(batch, length, settings.action_dim, generator=generator)

    def on_device(tensors: dict[str, Tensor]) -> dict[str, Tensor]:
        return {key: value.to(device) for key, value in tensors.items()}

    observation = {key: frames[key][:1, -1] for key in settings.camera_keys}
    observation[OBS_STATE] = states[:1, -1]
    diffusion_observation = {
        OBS_STATE: states[:1, -1],
        OBS_IMAGES: torch.stack([observation[key] for key in settings.camera_keys], dim=-4),
    }
    act_batch = {key: frames[key][:, -1] for key in settings.camera_keys}
    act_batch |= {
        OBS_STATE: states[:, -1],
        ACTION: actions[:, : settings.chunk_size],
        "action_is_pad": torch.zeros(batch, settings.chunk_size, dtype=torch.bool),
    }
    diffusion_batch = {key: frames[key][:, -steps:] for key in settings.camera_keys}
    diffusion_batch |= {
        OBS_STATE: states[:, -steps:],
        ACTION: actions[:, :horizon],
        "action_is_pad": torch.zeros(batch, horizon, dtype=torch.bool),
    }
    return BenchmarkInputs(
        *(on_device(d) for d in (observation, diffusion_observation, act_batch, diffusion_batch))
    )


def make_optimizer(policy: PreTrainedPolicy, implementation: str) -> torch.optim.Optimizer:
    """AdamW over the policy's own parameter groups, with its config's lr / weight decay."""
    config = policy.config
    flags = {"fused": {"fused": True}, "foreach": {"foreach": True}, "for-loop": {"foreach": False}}
    return torch.optim.AdamW(
        policy.get_optim_params(),
        lr=config.optimizer_lr,
        weight_decay=config.optimizer_weight_decay,
        **flags[implementation],
    )


# ----------------------------------------------------------------------------------------------------------
# FLOP counts
# ----------------------------------------------------------------------------------------------------------


def transformer_layers(policy: ACTPolicy) -> list[nn.Module]:
    """Every transformer layer of an ACT-family policy: VAE encoder (if any), encoder, decoder."""
    model = policy.model
    layers = list(model.vae_encoder.layers) if policy.config.use_vae else []
    return layers + list(model.encoder.layers) + list(model.decoder.layers)


def layer_ffn(layer: nn.Module) -> FeedForward:
    """The FFN sub-layer of an ACT transformer layer as a module, (S, B, D) -> (S, B, D).

    ACT computes it inline as linear2(dropout(activation(linear1(x)))); for MEAT, linear1 is the SparseMoE
    and the other three are identities, so the same wrapper runs either model's FFN exactly as ACT does.
    """
    return FeedForward(layer.linear1, layer.activation, layer.dropout, layer.linear2)


@torch.no_grad()
def count_ffn_macs(
    ffn: nn.Module, dim_model: int, n_tokens: int = 64, device: str = "cpu"
) -> dict[str, float]:
    """Counted multiply-accumulates per token of one FFN / MoE forward, split into FFN work and routing.

    Runs the module on `n_tokens` random tokens under `FlopCounterMode` (which counts the matmuls that really
    execute, so a MoE's count is the work of the experts each token was routed to) and divides by 2 * tokens.

    Returns:
        {"ffn": MACs/token of the expert or dense FFN matmuls, "router": MACs/token of the router matmul}.
    """
    was_training = ffn.training
    ffn.eval()
    x = torch.randn(n_tokens, 1, dim_model, device=device)
    with FlopCounterMode(display=False) as counter:
        ffn(x)
    ffn.train(was_training)
    total = counter.get_total_flops()
    router = sum(
        sum(counts.values()) for name, counts in counter.get_flop_counts().items() if name.endswith(".router")
    )
    return {"ffn": (total - router) / 2 / n_tokens, "router": router / 2 / n_tokens}


def policy_ffn_macs(policy: PreTrainedPolicy) -> dict[str, Any]:
    """FFN MACs per token for each transformer layer of an ACT-family policy (None entries for Diffusion)."""
    if not isinstance(policy, ACTPolicy):
        return {"per_layer": None, "total": None, "router": None}
    device = str(next(policy.parameters()).device)
    dim = policy.config.dim_model
    counts = [count_ffn_macs(layer_ffn(layer), dim, device=device) for layer in transformer_layers(policy)]
    per_layer = [c["ffn"] for c in counts]
    return {"per_layer": per_layer, "total": sum(per_layer), "router": sum(c["router"] for c in counts)}


# ----------------------------------------------------------------------------------------------------------
# The policy benchmark
# ----------------------------------------------------------------------------------------------------------


class PolicyBench:
    """One model under test: its callables for each figure, and the raw measurements."""

    def __init__(
        self, name: str, policy: PreTrainedPolicy, inputs: BenchmarkInputs, settings: BenchmarkSettings
    ):
        self.name = name
        self.policy = policy
        self.settings = settings
        self.device = torch.device(settings.device)
        self.is_diffusion = isinstance(policy, DiffusionPolicy)
        self.observation = inputs.observation
        self.diffusion_observation = inputs.diffusion_observation
        self.train_batch = inputs.diffusion_batch if self.is_diffusion else inputs.act_batch
        self.optimizer = make_optimizer(policy, settings.optimizer)
        self.times: dict[str, list[float]] = {"chunk": [], "select_mean": [], "select_max": [], "train": []}
        self.page_faults: dict[str, list[int]] = {"chunk": [], "train": []}
        self.chunk_flops = 0
        self.chunk_length = 0
        self.memory: dict[str, Any] = {}

    # Each figure is a (prepare, call) pair: `prepare` runs untimed right before the timed `call`.

    def prepare_chunk(self) -> None:
        self.policy.eval()
        if self.is_diffusion:
            # Diffusion predicts from its observation queue (n_obs_steps frames); fill it as select_action
            # would, so that the timed call is exactly `predict_action_chunk`.
            self.policy.reset()
            populate_queues(self.policy._queues, self.diffusion_observation)

    def chunk(self) -> Tensor:
        if self.is_diffusion:
            return self.policy.predict_action_chunk(self.diffusion_observation)
        return self.policy.predict_action_chunk(self.observation)

    def select_action_episode(self, steps: int) -> list[float]:
        """Seconds per `select_action` call over `steps` consecutive control steps of a fresh episode."""
        self.policy.eval()
        self.policy.reset()
        # select_action may modify the dict it gets (Diffusion pops "action"); give it a shallow copy.
        return [
            time_call(lambda: self.policy.select_action(dict(self.observation)), self.device)
            for _ in range(steps)
        ]

    def train_step(self) -> None:
        self.policy.train()
        loss, _ = self.policy.forward(self.train_batch)
        loss.backward()
        self.optimizer.step()
        # set_to_none frees the gradients, so each step allocates them anew (as lerobot-train does).
        self.optimizer.zero_grad(set_to_none=True)

    def drop_routing_records(self) -> None:
        """Free what MEAT's MoE layers keep of their last forward (`last_routing`, for routing statistics).

        A training forward (`MEATPolicy.forward`) drops these records first; inference replaces them layer by
        layer. Dropping them before a memory measurement keeps them out of its baseline (at batch 32, ~150 MB
        of layer inputs).
        """
        if isinstance(self.policy, MEATPolicy):
            for moe in self.policy.moe_modules():
                moe.last_routing = None

    def warm_up(self, n_plain: int, select_steps: int) -> None:
        """Untimed calls: `n_plain` chunk calls, then one that counts FLOPs and measures peak memory; at least
        one training step, then one that measures peak memory; then `n_plain` `select_action` episodes of
        `select_steps` steps, so that the first timed episode's slowest step is not a first-call cost.
        """
        for _ in range(n_plain):
            self.prepare_chunk()
            self.chunk()
        self.prepare_chunk()
        self.drop_routing_records()
        with PeakMemory(self.device) as inference_memory, FlopCounterMode(display=False) as flops:
            actions = self.chunk()
        self.chunk_flops = flops.get_total_flops()
        self.chunk_length = actions.shape[1]
        # At least one step first: AdamW creates its state on the first step, which is not a per-step cost.
        for _ in range(max(n_plain, 1)):
            self.train_step()
        self.drop_routing_records()
        with PeakMemory(self.device) as train_memory:
            self.train_step()
        self.policy.eval()
        weights = _tensor_bytes(self.policy.parameters()) + _tensor_bytes(self.policy.buffers())
        optimizer_state = _tensor_bytes(
            value
            for state in self.optimizer.state.values()
            for value in state.values()
            if torch.is_tensor(value)
        )
        self.memory = {
            "source": inference_memory.source,
            "weights_mb": _mb(weights),
            "optimizer_state_mb": _mb(optimizer_state),
            "inference_transient_mb": _mb(inference_memory.peak_bytes),
            "inference_peak_mb": _mb(weights + inference_memory.peak_bytes),
            # Gradients are allocated during the step (set_to_none), so they are in the transient part.
            "train_transient_mb": _mb(train_memory.peak_bytes),
            "train_peak_mb": _mb(weights + optimizer_state + train_memory.peak_bytes),
        }
        for _ in range(n_plain):
            self.select_action_episode(select_steps)

    def result(self) -> dict[str, Any]:
        if isinstance(self.policy, MEATPolicy):
            counts = parameter_counts(self.policy)
        else:  # dense: every parameter touches every token
            total = sum(p.numel() for p in self.policy.parameters())
            counts = {"total": total, "active_per_token": total}
        macs = policy_ffn_macs(self.policy)
        select_mean = summarize(self.times["select_mean"])
        return {
            "label": MODEL_LABELS[self.name],
            "policy_class": type(self.policy).__name__,
            "config": _config_summary(self.policy),
            "params_total": counts["total"],
            "params_active_per_token": counts["active_per_token"],
            "ffn_macs_per_token_per_layer": macs["per_layer"],
            "ffn_macs_per_token": macs["total"],
            "router_macs_per_token": macs["router"],
            "chunk_gflops": self.chunk_flops / 1e9,
            "chunk_length": self.chunk_length,
            "chunk_latency_ms": summarize(self.times["chunk"]),
            "select_action_ms_per_step": select_mean,
            "select_action_max_step_ms": summarize(self.times["select_max"]),
            "control_rate_hz": 1e3 / select_mean["median"],
            "train_step_ms": summarize(self.times["train"]),
            # Medians per call; see `time_and_count_faults`.
            "chunk_page_faults": float(statistics.median(self.page_faults["chunk"])),
            "train_step_page_faults": float(statistics.median(self.page_faults["train"])),
            "memory": self.memory,
        }


def _rotated(items: list[Any], shift: int) -> list[Any]:
    shift %= len(items)
    return items[shift:] + items[:shift]


def benchmark_policies(settings: BenchmarkSettings) -> dict[str, Any]:
    """Build every requested model, warm up, then time the interleaved repetitions.

    Returns:
        {"models": {name: {MODEL_FIELDS...}}, "ratios": {pair: {figure: value}}, "ratio_ci95": {pair:
        {timed figure: [low, high]}} (see `ratio_interval`), "tokens": {"encoder", "decoder"}, ...}.
    """
    device = torch.device(settings.device)
    policies = {name: build_policy(name, settings) for name in settings.models}
    diffusion_config = DiffusionConfig(
        **_features(settings), device=settings.device, **settings.diffusion_overrides
    )
    inputs = make_inputs(settings, diffusion_config.n_obs_steps, diffusion_config.horizon)
    benches = [PolicyBench(name, policy, inputs, settings) for name, policy in policies.items()]
    select_steps = {
        bench.name: diffusion_config.n_action_steps * settings.diffusion_select_cycles
        if bench.is_diffusion
        else settings.act_select_steps
        for bench in benches
    }

    per_rep = len(benches) * 3
    progress = tqdm(
        total=len(benches) + settings.repetitions * per_rep,
        desc="policies",
        disable=not settings.progress,
        file=sys.stderr,
    )
    for bench in benches:
        progress.set_postfix_str(f"warm-up {bench.name}")
        bench.warm_up(settings.warmup, select_steps[bench.name])
        progress.update()
    for rep in range(settings.repetitions):
        # Rotate the order every repetition so no model always runs right after the same other one.
        order = _rotated(benches, rep)
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} chunk {bench.name}")
            bench.prepare_chunk()
            seconds, page_faults = time_and_count_faults(bench.chunk, device)
            bench.times["chunk"].append(seconds)
            bench.page_faults["chunk"].append(page_faults)
            progress.update()
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} select_action {bench.name}")
            steps = bench.select_action_episode(select_steps[bench.name])
            bench.times["select_mean"].append(statistics.fmean(steps))
            bench.times["select_max"].append(max(steps))
            progress.update()
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} train {bench.name}")
            seconds, page_faults = time_and_count_faults(bench.train_step, device)
            bench.times["train"].append(seconds)
            bench.page_faults["train"].append(page_faults)
            progress.update()
    progress.close()

    tokens: dict[str, int | None] = {"encoder": None, "decoder": None}
    if "meat" in policies:
        for moe in policies["meat"].moe_modules():  # the routing of the last inference tells the lengths
            if moe.last_routing is not None and moe.stack in tokens:
                tokens[moe.stack] = moe.last_routing.sequence_shape[0]
    models = {bench.name: bench.result() for bench in benches}
    results = {
        "models": models,
        "ratios": policy_ratios(models),
        "ratio_ci95": policy_ratio_intervals(models),
        "tokens": tokens,
        "select_action_steps": select_steps,
    }
    if settings.profile:
        results["profile"] = {
            bench.name: {
                "chunk": profile_ops(lambda bench=bench: (bench.prepare_chunk(), bench.chunk()), device),
                "train_step": profile_ops(bench.train_step, device),
            }
            for bench in benches
            if bench.name in settings.profile_models
        }
    return results


def policy_ratios(models: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Ratios of medians (and of sizes) for each pair in RATIO_PAIRS whose two models were run."""
    ratios = {}
    for pair, (a, b) in RATIO_PAIRS.items():
        if a not in models or b not in models:
            continue
        ma, mb = models[a], models[b]
        ratios[pair] = {
            figure: ma[key]["median"] / mb[key]["median"] for figure, key in TIMED_RATIO_FIGURES.items()
        } | {
            "params_total": ma["params_total"] / mb["params_total"],
            "params_active_per_token": ma["params_active_per_token"] / mb["params_active_per_token"],
            "chunk_gflops": ma["chunk_gflops"] / mb["chunk_gflops"],
            "train_peak_memory": ma["memory"]["train_peak_mb"] / mb["memory"]["train_peak_mb"],
        }
    return ratios


def policy_ratio_intervals(models: dict[str, dict[str, Any]]) -> dict[str, dict[str, list[float]]]:
    """`ratio_interval` of each timed figure for each pair in RATIO_PAIRS whose two models were run."""
    return {
        pair: {
            figure: ratio_interval(models[a][key]["samples"], models[b][key]["samples"])
            for figure, key in TIMED_RATIO_FIGURES.items()
        }
        for pair, (a, b) in RATIO_PAIRS.items()
        if a in models and b in models
    }


# ----------------------------------------------------------------------------------------------------------
# The MoE layer micro-benchmark
# ----------------------------------------------------------------------------------------------------------


def encoder_tokens(settings: BenchmarkSettings) -> int:
    """ACT's encoder sequence length: latent + state + one token per ResNet feature-map pixel per camera.

    ResNet18 downsamples by 32 and every stride-2 stage rounds up (480x640 -> 15x20 = 300 pixels).
    """
    height, width = settings.image_size
    return 2 + len(settings.cameras) * math.ceil(height / 32) * math.ceil(width / 32)


def build_layers(settings: BenchmarkSettings) -> tuple[SparseMoE, FeedForward]:
    """The routed layer of the paper config and the dense FFN with the same active FLOPs (same seed)."""
    dim, ff = settings.layer_dims
    n_experts, top_k, n_shared = (settings.moe[k] for k in ("n_experts", "top_k", "n_shared_experts"))
    torch.manual_seed(settings.seed)
    experts = [FeedForward.new(dim, ff, 0.1, F.relu) for _ in range(n_experts)]
    shared = FeedForward.new(dim, ff, 0.1, F.relu) if n_shared else None
    moe = SparseMoE(experts, dim, top_k, shared, stack="bench")
    dense = FeedForward.new(dim, ff * (top_k + n_shared), 0.1, F.relu)
    return moe.to(settings.device), dense.to(settings.device)


def _layer_call(layer: nn.Module, x: Tensor, upstream: Tensor, mode: str) -> Callable[[], None]:
    """One call of `layer` on x (S, B, D) as the benchmark times it.

    mode "inference": eval mode under no_grad. mode "forward_backward": train mode (dropout on), forward then
    backward of `upstream` (S, B, D) into fresh parameter and input gradients.
    """
    training = mode == "forward_backward"
    x = x.detach().requires_grad_(training)

    def call() -> None:
        layer.train(training)
        if not training:
            with torch.no_grad():
                layer(x)
            return
        layer(x).backward(upstream)
        layer.zero_grad(set_to_none=True)
        x.grad = None

    return call


def _time_layers_interleaved(
    layers: dict[str, nn.Module],
    x: Tensor,
    upstream: Tensor,
    mode: str,
    repetitions: int,
    device: torch.device,
) -> tuple[dict[str, list[float]], dict[str, list[int]]]:
    """Seconds and minor page faults per call of each layer (see `_layer_call`), in a rotating order."""
    calls = {name: _layer_call(layer, x, upstream, mode) for name, layer in layers.items()}
    for call in calls.values():
        for _ in range(2):  # warm-up: the first calls allocate and pick kernels
            call()
    times: dict[str, list[float]] = {name: [] for name in layers}
    faults: dict[str, list[int]] = {name: [] for name in layers}
    for rep in range(repetitions):
        for name in _rotated(list(layers), rep):
            seconds, page_faults = time_and_count_faults(calls[name], device)
            times[name].append(seconds)
            faults[name].append(page_faults)
    return times, faults


def benchmark_moe_layer(settings: BenchmarkSettings) -> dict[str, Any]:
    """SparseMoE vs the FLOP-matched dense FFN at the decoder and encoder token counts.

    For batch 1 (inference as deployed) and `settings.batch_size` (training), and for each stack, times
    inference (eval, no_grad) and forward + backward (train mode, dropout on in both layers: equal dropout
    work, since the dense hidden width equals the active experts' total hidden width), interleaved.

    Returns:
        {"dims", "macs_per_token": {"moe", "moe_router", "dense"}, "cases": [{batch, stack, tokens, mode,
        moe_ms, dense_ms, ratio, ratio_ci95, ratio_of_min, moe_page_faults, dense_page_faults}]}
        (page faults: median minor page faults per call, see `_time_layers_interleaved`).
    """
    device = torch.device(settings.device)
    dim, ff = settings.layer_dims
    moe, dense = build_layers(settings)
    moe_macs = count_ffn_macs(moe, dim, device=settings.device)
    dense_macs = count_ffn_macs(dense, dim, device=settings.device)
    sequence = {"decoder": settings.chunk_size, "encoder": encoder_tokens(settings)}
    batches = sorted(set(settings.layer_batches or (1, settings.batch_size)))
    generator = torch.Generator().manual_seed(settings.seed)
    cases = []
    progress = tqdm(
        total=len(batches) * len(sequence) * 2, desc="layer", disable=not settings.progress, file=sys.stderr
    )
    for batch in batches:
        for stack, seq_len in sequence.items():
            x = torch.randn(seq_len, batch, dim, generator=generator).to(device)  # (S, B, D)
            upstream = torch.randn(seq_len, batch, dim, generator=generator).to(device)
            for mode in ("inference", "forward_backward"):
                times, faults = _time_layers_interleaved(
                    {"moe": moe, "dense": dense}, x, upstream, mode, settings.layer_repetitions, device
                )
                moe_ms, dense_ms = summarize(times["moe"]), summarize(times["dense"])
                cases.append(
                    {
                        "batch": batch,
                        "stack": stack,
                        "tokens": seq_len * batch,
                        "mode": mode,
                        "moe_ms": moe_ms,
                        "dense_ms": dense_ms,
                        "ratio": moe_ms["median"] / dense_ms["median"],
                        "ratio_ci95": ratio_interval(times["moe"], times["dense"]),
                        # Contention from other processes only adds time: the ratio of the fastest runs is
                        # a second, less noisy estimate of the intrinsic cost.
                        "ratio_of_min": moe_ms["min"] / dense_ms["min"],
                        "moe_page_faults": float(statistics.median(faults["moe"])),
                        "dense_page_faults": float(statistics.median(faults["dense"])),
                    }
                )
                progress.update()
    progress.close()
    results: dict[str, Any] = {
        "dims": {
            "dim_model": dim,
            "dim_feedforward": ff,
            **settings.moe,
            "dense_feedforward": dense.linear1.out_features,
        },
        "macs_per_token": {
            "moe": moe_macs["ffn"],
            "moe_router": moe_macs["router"],
            "dense": dense_macs["ffn"],
        },
        "cases": cases,
    }
    if settings.profile:
        results["profile"] = _profile_layers(moe, dense, settings)
    return results


def _profile_layers(moe: SparseMoE, dense: FeedForward, settings: BenchmarkSettings) -> dict[str, Any]:
    """Op tables of both layers at batch-1 decoder tokens, inference and forward + backward (5 calls each)."""
    device = torch.device(settings.device)
    x = torch.randn(settings.chunk_size, 1, settings.layer_dims[0], device=device)
    upstream = torch.randn_like(x)
    tables: dict[str, Any] = {}
    for mode in ("inference", "forward_backward"):
        for name, layer in (("moe", moe), ("dense", dense)):
            calls = _layer_call(layer, x, upstream, mode)
            calls()  # warm
            tables[f"{name}_{mode}"] = profile_ops(calls, device, n_calls=5)
    return tables


# ----------------------------------------------------------------------------------------------------------
# Targets, environment, report
# ----------------------------------------------------------------------------------------------------------

LAYER_TARGET = 1.10
POLICY_TARGET = 1.10
DIFFUSION_TARGET = 16.0


def _target(name: str, value: float, ci95: list[float], threshold: float, at_most: bool) -> dict[str, Any]:
    """One target row: `value <= threshold` (at_most) or `value >= threshold` (not at_most).

    `decided`: the whole 95% interval lies on one side of the threshold, so the verdict does not hinge on this
    run's noise.
    """

    def meets(x: float) -> bool:
        return x <= threshold if at_most else x >= threshold

    return {
        "target": name,
        "value": value,
        "ci95": ci95,
        "threshold": f"{'<=' if at_most else '>='} {threshold}",
        "met": meets(value),
        "decided": meets(ci95[0]) == meets(ci95[1]),
    }


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's targets against the measured ratios (only for the parts that were run)."""
    targets = [
        _target(
            f"MoE layer / dense layer, {case['mode']}, {case['stack']} tokens, batch {case['batch']}",
            case["ratio"],
            case["ratio_ci95"],
            LAYER_TARGET,
            at_most=True,
        )
        for case in results.get("layer", {}).get("cases", [])
    ]
    ratios, intervals = results.get("ratios", {}), results.get("ratio_ci95", {})
    if "meat/dense_act" in ratios:
        for figure in ("chunk_latency", "train_step"):
            targets.append(
                _target(
                    f"MEAT / FLOP-matched dense ACT, {figure}",
                    ratios["meat/dense_act"][figure],
                    intervals["meat/dense_act"][figure],
                    POLICY_TARGET,
                    at_most=True,
                )
            )
    if "diffusion/meat" in ratios:
        targets.append(
            _target(
                "Diffusion / MEAT, chunk_latency",
                ratios["diffusion/meat"]["chunk_latency"],
                intervals["diffusion/meat"]["chunk_latency"],
                DIFFUSION_TARGET,
                at_most=False,
            )
        )
    return targets


def _cpu_name() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def environment(settings: BenchmarkSettings) -> dict[str, Any]:
    """What the numbers were measured on (load average: other processes share the CPU)."""
    import lerobot

    device = torch.device(settings.device)
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "lerobot": getattr(lerobot, "__version__", "unknown"),
        "platform": platform.platform(),
        "cpu": _cpu_name(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "total_memory_gb": psutil.virtual_memory().total / 2**30,
        "device": settings.device,
    }
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
        info["cuda"] = torch.version.cuda
        info["tf32_matmul"] = torch.backends.cuda.matmul.allow_tf32
        info["cudnn_tf32"] = torch.backends.cudnn.allow_tf32
        info["cudnn_benchmark"] = torch.backends.cudnn.benchmark
    return info


@contextlib.contextmanager
def lerobot_cuda_backends(device: torch.device, enabled: bool) -> Iterator[None]:
    """On CUDA, the backend flags lerobot-train and lerobot-eval set before they run a policy (cuDNN
    autotuning, TF32 matmuls), restored on exit. On the CPU, or when not `enabled`, nothing changes.
    """
    if device.type != "cuda" or not enabled:
        yield
        return
    previous = (torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32)
    torch.backends.cudnn.benchmark = True
    torch.backends.cuda.matmul.allow_tf32 = True
    try:
        yield
    finally:
        torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32 = previous


def run_benchmark(settings: BenchmarkSettings) -> dict[str, Any]:
    """The whole benchmark as a JSON-serializable dict (see MODEL_FIELDS for what each model entry holds)."""
    previous_threads = torch.get_num_threads()
    if settings.threads is not None:
        torch.set_num_threads(settings.threads)
    try:
        with lerobot_cuda_backends(torch.device(settings.device), settings.lerobot_cuda_flags):
            results: dict[str, Any] = {
                "settings": dataclasses.asdict(settings),
                "environment": environment(settings),
            }
            results["environment"]["load_average_start"] = list(os.getloadavg())
            start = time.perf_counter()
            if settings.run_policies:
                results.update(benchmark_policies(settings))
            if settings.run_layer:
                results["layer"] = benchmark_moe_layer(settings)
            results["targets"] = evaluate_targets(results)
            results["wall_time_s"] = time.perf_counter() - start
            results["environment"]["load_average_end"] = list(os.getloadavg())
            results["environment"]["process_peak_rss_mb"] = _peak_rss_mb()
    finally:
        torch.set_num_threads(previous_threads)  # a library call should not leave the process changed
    return results


def _peak_rss_mb() -> float | None:
    try:
        import resource
    except ImportError:  # not on Windows
        return None
    # ru_maxrss is in KiB on Linux (bytes on macOS).
    scale = 1 if sys.platform == "darwin" else 1024
    return _mb(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale)


def _spread(stats: dict[str, Any], unit: float = 1.0, digits: int = 1) -> str:
    median, low, high = (f"{stats[key] / unit:.{digits}f}" for key in ("median", "min", "max"))
    return f"{median} ({low}–{high})"


def _interval(ci95: list[float], digits: int = 3) -> str:
    return f"{ci95[0]:.{digits}f}–{ci95[1]:.{digits}f}"


def _millions(value: float | None) -> str:
    return "–" if value is None else f"{value / 1e6:.1f}"


def markdown_report(results: dict[str, Any]) -> str:
    """The results as Markdown tables: models, ratios, layer micro-benchmark, targets."""
    settings, env = results["settings"], results["environment"]
    lines = []
    device = (
        env.get("gpu", env["cpu"])
        if settings["device"] != "cpu"
        else f"{env['cpu']}, {env['torch_threads']} threads"
    )
    height, width = settings["image_size"]
    lines.append(
        f"Device: {settings['device']} ({device}); torch {env['torch']}, lerobot {env['lerobot']}; "
        f"{len(settings['cameras'])} camera(s) {height}x{width}, state {settings['state_dim']}, "
        f"chunk {settings['chunk_size']}; {settings['repetitions']} repetitions, median (min–max); "
        f"AdamW {settings['optimizer']}"
        + (
            f"; TF32 matmuls {'on' if env['tf32_matmul'] else 'off'}, "
            f"cudnn.benchmark {'on' if env['cudnn_benchmark'] else 'off'}"
            if "tf32_matmul" in env
            else ""
        )
        + (" — QUICK MODE, tiny dims: not real figures" if settings["quick"] else "")
    )
    lines.append("")
    if "models" in results:
        batch = settings["batch_size"]
        lines += [
            f"| Model | Params total (M) | Active / token (M) | FFN MACs / token (M) | Chunk GFLOPs "
            f"| Chunk latency, batch 1 (ms) | select_action (ms / step) | Control rate (Hz) "
            f"| Train step, batch {batch} (ms) | Peak mem. inference (MB) | Peak mem. train (MB) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for model in results["models"].values():
            memory = model["memory"]
            lines.append(
                f"| {model['label']} | {_millions(model['params_total'])} "
                f"| {_millions(model['params_active_per_token'])} | {_millions(model['ffn_macs_per_token'])} "
                f"| {model['chunk_gflops']:.1f} | {_spread(model['chunk_latency_ms'])} "
                f"| {_spread(model['select_action_ms_per_step'])} | {model['control_rate_hz']:.2f} "
                f"| {_spread(model['train_step_ms'], digits=0)} | {memory['inference_peak_mb']:.0f} "
                f"| {memory['train_peak_mb']:.0f} |"
            )
        faults = "; ".join(
            f"{model['label']} {model['chunk_page_faults']:.0f} / {model['train_step_page_faults']:.0f}"
            for model in results["models"].values()
        )
        lines += ["", f"Host minor page faults per call (median), chunk / train step: {faults}.", ""]
        if results["ratios"]:
            lines += [
                "| Ratio | Chunk latency | select_action / step | Train step | Params total | Active params "
                "| Chunk GFLOPs | Peak train memory |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for pair, r in results["ratios"].items():
                ci = results["ratio_ci95"][pair]
                timed = " | ".join(
                    f"{r[figure]:.2f} ({_interval(ci[figure], digits=2)})" for figure in TIMED_RATIO_FIGURES
                )
                lines.append(
                    f"| {pair} | {timed} | {r['params_total']:.2f} | {r['params_active_per_token']:.2f} "
                    f"| {r['chunk_gflops']:.2f} | {r['train_peak_memory']:.2f} |"
                )
            lines += ["", "Timed ratios: ratio of medians (paired-bootstrap 95% CI).", ""]
    if "layer" in results:
        layer = results["layer"]
        dims, macs = layer["dims"], layer["macs_per_token"]
        lines.append(
            f"MoE layer: d={dims['dim_model']}, {dims['n_experts']} experts of ff {dims['dim_feedforward']}, "
            f"top-{dims['top_k']}, {dims['n_shared_experts']} shared; dense ff {dims['dense_feedforward']}. "
            f"Counted MACs/token: MoE {macs['moe'] / 1e6:.3f}M (+ router {macs['moe_router'] / 1e3:.1f}k), "
            f"dense {macs['dense'] / 1e6:.3f}M. {settings['layer_repetitions']} repetitions, "
            "median (min–max)."
        )
        lines += [
            "",
            "| Batch | Stack | Tokens | Mode | MoE (ms) | Dense (ms) | MoE / dense | 95% CI "
            "| Host page faults / call, MoE / dense |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for case in layer["cases"]:
            lines.append(
                f"| {case['batch']} | {case['stack']} | {case['tokens']} | {case['mode']} "
                f"| {_spread(case['moe_ms'], digits=2)} | {_spread(case['dense_ms'], digits=2)} "
                f"| {case['ratio']:.3f} | {_interval(case['ratio_ci95'])} "
                f"| {case['moe_page_faults']:.0f} / {case['dense_page_faults']:.0f} |"
            )
        lines.append("")
    profiles = {
        f"{name} {figure}": table
        for name, figures in results.get("profile", {}).items()
        for figure, table in figures.items()
    }
    profiles |= {
        f"layer {name}": table for name, table in results.get("layer", {}).get("profile", {}).items()
    }
    if profiles:
        lines += ["| Profile (self time per call) | Total (ms) | Top ops: ms (calls) |", "|---|---|---|"]
        for label, table in profiles.items():
            ops = "; ".join(
                f"{op['op'].removeprefix('aten::')} {op['self_ms']:.1f} ({op['calls']:g})"
                for op in table["ops"][:6]
            )
            lines.append(f"| {label} | {table['total_ms']:.1f} | {ops} |")
        lines.append("")
    if results["targets"]:
        lines += ["| Target | Measured | 95% CI | Threshold | Met |", "|---|---|---|---|---|"]
        for target in results["targets"]:
            verdict = "yes" if target["met"] else "NO"
            if not target["decided"]:
                verdict += " (CI spans the threshold)"
            lines.append(
                f"| {target['target']} | {target['value']:.3f} | {_interval(target['ci95'])} "
                f"| {target['threshold']} | {verdict} |"
            )
        lines += [
            "",
            "95% CI: percentile bootstrap over the repetitions, each repetition's pair of timings kept "
            "together.",
            "",
        ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-bench",
        description="Benchmark MEAT against ACT, a FLOP-matched dense ACT and Diffusion Policy, and the MoE "
        "layer against the dense FFN of equal active FLOPs.",
    )
    defaults = BenchmarkSettings()
    parser.add_argument("--device", default=defaults.device, help="cpu, cuda or cuda:N")
    parser.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"), default=None)
    parser.add_argument("--cameras", nargs="+", default=None, help="camera names (default: top)")
    parser.add_argument("--batch-size", type=int, default=None, help="training-step batch (default 2)")
    parser.add_argument(
        "--repetitions", type=int, default=None, help="timed repetitions per figure (default 5)"
    )
    parser.add_argument("--warmup", type=int, default=None, help="untimed calls before timing (default 1)")
    parser.add_argument(
        "--act-select-steps",
        type=int,
        default=None,
        help="select_action calls per repetition for the ACT family (default 4; Diffusion: one queue cycle)",
    )
    parser.add_argument(
        "--layer-batches",
        type=int,
        nargs="+",
        default=None,
        help="batch sizes of the layer micro-benchmark (default: 1 and --batch-size)",
    )
    parser.add_argument(
        "--layer-repetitions", type=int, default=None, help="layer micro-benchmark repetitions (default 20)"
    )
    parser.add_argument("--optimizer", choices=["fused", "foreach", "for-loop"], default=None)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch.set_num_threads (default: PyTorch's)"
    )
    parser.add_argument("--models", nargs="+", choices=MODEL_NAMES, default=None)
    parser.add_argument("--seed", type=int, default=None)
    part = parser.add_mutually_exclusive_group()
    part.add_argument("--layer", action="store_true", help="run only the MoE layer micro-benchmark")
    part.add_argument("--no-layer", action="store_true", help="skip the MoE layer micro-benchmark")
    parser.add_argument("--quick", action="store_true", help="tiny dims and few repetitions (smoke test)")
    parser.add_argument(
        "--profile", action="store_true", help="add torch.profiler op tables (MEAT, dense ACT, both layers)"
    )
    parser.add_argument("--output", type=Path, default=None, help="write the JSON results here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the Markdown tables here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--no-lerobot-cuda-flags",
        action="store_true",
        help="on CUDA, keep PyTorch's defaults (fp32 matmuls, no cuDNN autotuning) instead of the TF32 "
        "matmuls and cudnn.benchmark that lerobot-train / lerobot-eval set",
    )
    return parser


def settings_from_args(args: argparse.Namespace) -> BenchmarkSettings:
    """Settings from parsed CLI arguments: --quick starts from `quick_settings`, explicit flags override."""
    overrides: dict[str, Any] = {"device": args.device}
    for arg, key in (
        ("batch_size", "batch_size"),
        ("repetitions", "repetitions"),
        ("warmup", "warmup"),
        ("act_select_steps", "act_select_steps"),
        ("layer_repetitions", "layer_repetitions"),
        ("optimizer", "optimizer"),
        ("threads", "threads"),
        ("seed", "seed"),
    ):
        if getattr(args, arg) is not None:
            overrides[key] = getattr(args, arg)
    if args.layer_batches is not None:
        overrides["layer_batches"] = tuple(args.layer_batches)
    if args.image_size is not None:
        overrides["image_size"] = tuple(args.image_size)
    if args.cameras is not None:
        overrides["cameras"] = tuple(args.cameras)
    if args.models is not None:
        overrides["models"] = tuple(args.models)
    overrides["run_policies"] = not args.layer
    overrides["run_layer"] = not args.no_layer
    overrides["progress"] = not args.no_progress
    overrides["profile"] = args.profile
    overrides["lerobot_cuda_flags"] = not args.no_lerobot_cuda_flags
    return quick_settings(**overrides) if args.quick else BenchmarkSettings(**overrides)


def main(argv: list[str] | None = None) -> int:
    """`lerobot-meat-bench`: run, print the Markdown tables, optionally write JSON / Markdown files."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    results = run_benchmark(settings)
    report = markdown_report(results)
    print(report)
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2, default=str) + "\n")
    markdown_path = args.markdown or (args.output.with_suffix(".md") if args.output is not None else None)
    if markdown_path is not None:
        markdown_path.parent.mkdir(parents=True, exist_ok=True)
        markdown_path.write_text(report + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
