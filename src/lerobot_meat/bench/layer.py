"""The MoE layer micro-benchmark: one `SparseMoE` against the dense FFN with the same active FLOPs.

At ALOHA's token counts (decoder: the action chunk; encoder: latent + state + image features), for each
batch, inference (eval, no_grad) and forward + backward (train mode, dropout on in both layers: equal
dropout work, since the dense hidden width equals the active experts' total hidden width), interleaved.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm.auto import tqdm

from lerobot_meat.bench.flops import count_ffn_macs
from lerobot_meat.bench.measure import rotated, time_and_count_faults
from lerobot_meat.bench.profiling import profile_ops
from lerobot_meat.bench.records import LayerCase, LayerDims, LayerMacs, LayerProfile, LayerResults
from lerobot_meat.bench.settings import BenchmarkSettings
from lerobot_meat.bench.stats import median_count, ratio_interval, summarize
from lerobot_meat.moe import FeedForward, SparseMoE

MODES = ("inference", "forward_backward")
_DROPOUT = 0.1  # ACT's default, in both layers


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
    experts = [FeedForward.new(dim, ff, _DROPOUT, F.relu) for _ in range(n_experts)]
    shared = FeedForward.new(dim, ff, _DROPOUT, F.relu) if n_shared else None
    moe = SparseMoE(experts, dim, top_k, shared, stack="bench")
    dense = FeedForward.new(dim, ff * (top_k + n_shared), _DROPOUT, F.relu)
    return moe.to(settings.device), dense.to(settings.device)


def layer_call(layer: nn.Module, x: Tensor, upstream: Tensor, mode: str) -> Callable[[], None]:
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


def time_layers_interleaved(
    layers: dict[str, nn.Module],
    x: Tensor,
    upstream: Tensor,
    mode: str,
    repetitions: int,
    device: torch.device,
) -> tuple[dict[str, list[float]], dict[str, list[int]]]:
    """Seconds and minor page faults per call of each layer (see `layer_call`), in a rotating order."""
    calls = {name: layer_call(layer, x, upstream, mode) for name, layer in layers.items()}
    for call in calls.values():
        for _ in range(2):  # warm-up: the first calls allocate and pick kernels
            call()
    times: dict[str, list[float]] = {name: [] for name in layers}
    faults: dict[str, list[int]] = {name: [] for name in layers}
    for rep in range(repetitions):
        for name in rotated(list(layers), rep):
            seconds, page_faults = time_and_count_faults(calls[name], device)
            times[name].append(seconds)
            faults[name].append(page_faults)
    return times, faults


def _case(
    batch: int,
    stack: str,
    tokens: int,
    mode: str,
    times: dict[str, list[float]],
    faults: dict[str, list[int]],
) -> LayerCase:
    moe_ms, dense_ms = summarize(times["moe"]), summarize(times["dense"])
    return LayerCase(
        batch=batch,
        stack=stack,
        tokens=tokens,
        mode=mode,
        moe_ms=moe_ms,
        dense_ms=dense_ms,
        ratio=moe_ms.median / dense_ms.median,
        ratio_ci95=ratio_interval(moe_ms.samples, dense_ms.samples),
        ratio_of_min=moe_ms.min / dense_ms.min,
        moe_page_faults=median_count(faults["moe"]),
        dense_page_faults=median_count(faults["dense"]),
    )


def benchmark_moe_layer(settings: BenchmarkSettings) -> LayerResults:
    """SparseMoE vs the FLOP-matched dense FFN at the decoder and encoder token counts.

    Batches: `settings.layer_batches`, by default 1 (inference as deployed) and `settings.batch_size`
    (training).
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
        total=len(batches) * len(sequence) * len(MODES),
        desc="layer",
        disable=not settings.progress,
        file=sys.stderr,
    )
    for batch in batches:
        for stack, seq_len in sequence.items():
            x = torch.randn(seq_len, batch, dim, generator=generator).to(device)  # (S, B, D)
            upstream = torch.randn(seq_len, batch, dim, generator=generator).to(device)
            for mode in MODES:
                times, faults = time_layers_interleaved(
                    {"moe": moe, "dense": dense}, x, upstream, mode, settings.layer_repetitions, device
                )
                cases.append(_case(batch, stack, seq_len * batch, mode, times, faults))
                progress.update()
    progress.close()
    return LayerResults(
        dims=LayerDims(
            dim_model=dim,
            dim_feedforward=ff,
            n_experts=settings.moe["n_experts"],
            top_k=settings.moe["top_k"],
            n_shared_experts=settings.moe["n_shared_experts"],
            dense_feedforward=dense.linear1.out_features,
        ),
        macs_per_token=LayerMacs(moe=moe_macs.ffn, moe_router=moe_macs.router, dense=dense_macs.ffn),
        cases=cases,
        profile=profile_layers(moe, dense, settings) if settings.profile else None,
    )


def profile_layers(moe: SparseMoE, dense: FeedForward, settings: BenchmarkSettings) -> LayerProfile:
    """Op tables of both layers at batch-1 decoder tokens, inference and forward + backward (5 calls each)."""
    device = torch.device(settings.device)
    x = torch.randn(settings.chunk_size, 1, settings.layer_dims[0], device=device)
    upstream = torch.randn_like(x)
    tables = {}
    for mode in MODES:
        for name, layer in (("moe", moe), ("dense", dense)):
            call = layer_call(layer, x, upstream, mode)
            call()  # warm
            tables[f"{name}_{mode}"] = profile_ops(call, device, n_calls=5)
    return LayerProfile(**tables)
