"""Wall time of one SparseMoE layer per dispatch, eager, at the paper's layer dims, and its distance from the
layer's roofline.

Inference is a no-grad forward in eval mode; training is forward + backward in train mode (dropout 0, so every
dispatch computes the same thing). Prints the median of `--repetitions` timed calls after one warm-up call,
per dispatch and token count; each dispatch is also checked against "sorted" on the same input.

The roofline is the layer's least possible time on this machine, max(FLOP bound, weight-byte bound), from
peaks measured first as benchmarks/linear_per_call_cost_packing_vs_dram.py measures its GFLOP/s and DRAM
reads: the FLOP rate is the best an expert-shaped or dense-FFN-shaped linear reaches at 400-3200 rows, the
bandwidth a read of a buffer far larger than the last-level cache. The layer's work is what routing asks
for: the router, the shared expert on every token and K routed experts per token (2 FLOPs per multiply-add),
and each expert's weights read once; training counts 3x both (forward, input gradient, weight gradient).

    python benchmarks/moe_dispatch.py            # d=512, ff=3200, 4 experts top-2, T=100,302,3200
    python benchmarks/moe_dispatch.py --tokens='[100]' --repetitions=5
"""

import statistics
import sys
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from lerobot_meat.command_line import Command
from lerobot_meat.moe import DISPATCHES, FeedForward, SparseMoE


@dataclass
class MoEDispatchConfig:
    dim: int = 512  # the model dim
    ff: int = 3200  # each expert's feed-forward width
    experts: int = 4  # routed experts
    top_k: int = 2  # experts per token
    tokens: list[int] = field(default_factory=lambda: [100, 302, 3200])  # token counts to time
    repetitions: int = 3  # timed calls per figure (the median is printed)
    dispatches: list[str] = field(default_factory=lambda: list(DISPATCHES))  # of moe.DISPATCHES
    train_max_tokens: int = 302  # time training only up to this many tokens
    # measure the peaks first, print each time's ratio to its roofline and time a dense FFN of equal FLOPs
    roofline: bool = True

    def __post_init__(self) -> None:
        unknown = sorted(set(self.dispatches) - set(DISPATCHES))
        if unknown or not self.dispatches:
            raise ValueError(f"--dispatches must be a non-empty subset of {list(DISPATCHES)}, got {unknown}")
        if self.repetitions < 1 or not self.tokens or min(self.tokens) < 1:
            raise ValueError("--repetitions must be >= 1 and --tokens a non-empty list of positive counts")


def build(dim: int, ff: int, n_experts: int, top_k: int) -> SparseMoE:
    torch.manual_seed(0)
    experts = [FeedForward.new(dim, ff, 0.0, F.relu) for _ in range(n_experts)]
    return SparseMoE(experts, dim, top_k, FeedForward.new(dim, ff, 0.0, F.relu), "encoder", 0)


def timed(fn, reps: int) -> float:
    fn()  # warm-up: allocator and thread pool
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


@dataclass
class Peaks:
    flops_per_s: float  # the best FLOP rate a linear of the layer's shapes reaches
    bytes_per_s: float  # read bandwidth from DRAM


@dataclass
class LayerWork:
    """What one forward of a layer must do at least: FLOPs (2 per multiply-add) and weight bytes read."""

    flops: int
    weight_bytes: int

    def roofline_seconds(self, peaks: Peaks, training: bool) -> float:
        """max(FLOP bound, weight-byte bound); training is 3 such passes (forward, input and weight grads)."""
        passes = 3 if training else 1
        return passes * max(self.flops / peaks.flops_per_s, self.weight_bytes / peaks.bytes_per_s)


def measure_peaks(dim: int, widths: list[int], reps: int) -> Peaks:
    """The two roofs, measured as linear_per_call_cost_packing_vs_dram.py measures its GFLOP/s and DRAM reads:
    the FLOP rate is the best one dim -> width linear reaches over `widths` and 400-3200 rows (a fit's slope
    can come out below what a layer then reaches), the bandwidth one read of a buffer far larger than L3."""
    rates = []
    for width in widths:
        layer = torch.nn.Linear(dim, width)
        for rows in (400, 800, 1600, 3200):
            x = torch.randn(rows, dim)
            with torch.no_grad():
                seconds = timed(lambda x=x, layer=layer: layer(x), max(reps, 5))
            rates.append(2 * rows * dim * width / seconds)
    buffer = torch.ones(256 * 2**20 // 4)  # 256 MiB: far larger than a CPU's last-level cache
    read_s = timed(buffer.sum, max(reps, 5))
    return Peaks(flops_per_s=max(rates), bytes_per_s=buffer.numel() * 4 / read_s)


def ffn_work(n_tokens: int, dim: int, ff: int) -> LayerWork:
    return LayerWork(flops=2 * n_tokens * 2 * dim * ff, weight_bytes=4 * 2 * dim * ff)


def moe_work(config: MoEDispatchConfig, n_tokens: int) -> LayerWork:
    """The routed work: router, shared expert on every token, K experts per token, every weight read once."""
    expert = ffn_work(n_tokens, config.dim, config.ff)
    return LayerWork(
        flops=2 * n_tokens * config.dim * config.experts + expert.flops * (1 + config.top_k),
        weight_bytes=expert.weight_bytes * (config.experts + 1),
    )


def time_layer(layer: torch.nn.Module, x: torch.Tensor, train: bool, reps: int) -> tuple[float, float | None]:
    """Median seconds of an inference forward and (if `train`) of a forward + backward."""
    layer.eval()
    with torch.no_grad():
        infer = timed(lambda: layer(x), reps)
    if not train:
        return infer, None
    layer.train()
    x_grad = x.clone().requires_grad_(True)
    seconds = timed(lambda: layer(x_grad).sum().backward(), reps)
    layer.zero_grad(set_to_none=True)
    return infer, seconds


def time_dispatches(config: MoEDispatchConfig) -> None:
    moe = build(config.dim, config.ff, config.experts, config.top_k)
    torch.manual_seed(0)
    dense = FeedForward.new(config.dim, (1 + config.top_k) * config.ff, 0.0, F.relu)  # equal active FLOPs
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; d={config.dim} ff={config.ff} "
        f"N={config.experts} K={config.top_k}; median of {config.repetitions} (ms); 'dense FFN': one FFN "
        f"of width {(1 + config.top_k) * config.ff}, the layer's active FLOPs"
    )
    widths = [config.ff, (1 + config.top_k) * config.ff]
    peaks = measure_peaks(config.dim, widths, config.repetitions) if config.roofline else None
    if peaks is not None:
        print(f"peaks: {peaks.flops_per_s / 1e9:.1f} GFLOP/s, {peaks.bytes_per_s / 1e9:.1f} GB/s read")
    header = f"{'T':>6} {'dispatch':>9} {'inference':>10} {'training':>10} {'max |diff|':>11}"
    print(header + (f" {'inf./roof':>10} {'train/roof':>10}" if peaks else ""))
    for n_tokens in config.tokens:
        x = torch.randn(n_tokens, 1, config.dim)
        moe.dispatch = "sorted"
        with torch.no_grad():
            reference = moe.eval()(x)
        rows: list[tuple[str, torch.nn.Module, LayerWork]] = [
            (dispatch, moe, moe_work(config, n_tokens)) for dispatch in config.dispatches
        ]
        if peaks is not None:
            rows.append(("dense FFN", dense, ffn_work(n_tokens, config.dim, (1 + config.top_k) * config.ff)))
        for label, layer, work in rows:
            diff = "-"
            if layer is moe:
                moe.dispatch = label
                with torch.no_grad():
                    diff = f"{(moe.eval()(x) - reference).abs().max().item():.1e}"
            infer, train = time_layer(layer, x, n_tokens <= config.train_max_tokens, config.repetitions)
            train_ms = "-" if train is None else f"{train * 1e3:.1f}"
            line = f"{n_tokens:>6} {label:>9} {infer * 1e3:>10.1f} {train_ms:>10} {diff:>11}"
            if peaks is not None:
                train_roof = "-" if train is None else f"{train / work.roofline_seconds(peaks, True):.2f}"
                line += f" {infer / work.roofline_seconds(peaks, False):>10.2f} {train_roof:>10}"
            print(line, flush=True)


COMMAND = Command(
    prog="benchmarks/moe_dispatch.py",
    config_class=MoEDispatchConfig,
    run=time_dispatches,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
