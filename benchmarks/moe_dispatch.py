"""Wall time of one SparseMoE layer per dispatch, eager, at the paper's layer dims.

Inference is a no-grad forward in eval mode; training is forward + backward in train mode (dropout 0, so every
dispatch computes the same thing). Prints the median of `--repetitions` timed calls after one warm-up call,
per dispatch and token count; each dispatch is also checked against "sorted" on the same input.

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


def time_dispatches(config: MoEDispatchConfig) -> None:
    moe = build(config.dim, config.ff, config.experts, config.top_k)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; d={config.dim} ff={config.ff} "
        f"N={config.experts} K={config.top_k}; median of {config.repetitions} (ms)"
    )
    print(f"{'T':>6} {'dispatch':>9} {'inference':>10} {'training':>10} {'max |diff|':>11}")
    for n_tokens in config.tokens:
        x = torch.randn(n_tokens, 1, config.dim)
        moe.dispatch = "sorted"
        with torch.no_grad():
            reference = moe.eval()(x)
        for dispatch in config.dispatches:
            moe.dispatch = dispatch
            moe.eval()
            with torch.no_grad():
                diff = (moe(x) - reference).abs().max().item()
                infer = timed(lambda x=x: moe(x), config.repetitions)
            train = "-"
            if n_tokens <= config.train_max_tokens:
                moe.train()
                x_grad = x.clone().requires_grad_(True)
                seconds = timed(lambda x_grad=x_grad: moe(x_grad).sum().backward(), config.repetitions)
                moe.zero_grad(set_to_none=True)
                train = f"{seconds * 1e3:.1f}"
            print(f"{n_tokens:>6} {dispatch:>9} {infer * 1e3:>10.1f} {train:>10} {diff:>11.1e}", flush=True)


COMMAND = Command(
    prog="benchmarks/moe_dispatch.py",
    config_class=MoEDispatchConfig,
    run=time_dispatches,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
