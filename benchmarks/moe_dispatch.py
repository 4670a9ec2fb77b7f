"""Wall time of one SparseMoE layer per dispatch, eager, at the paper's layer dims.

Inference is a no-grad forward in eval mode; training is forward + backward in train mode (dropout 0, so every
dispatch computes the same thing). Prints the median of `--reps` timed calls after one warm-up call, per
dispatch and token count; each dispatch is also checked against "sorted" on the same input.

    python benchmarks/moe_dispatch.py            # d=512, ff=3200, 4 experts top-2, T=100,302,3200
    python benchmarks/moe_dispatch.py --tokens 100 --reps 5
"""

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from lerobot_meat.moe import DISPATCHES, FeedForward, SparseMoE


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


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dim", type=int, default=512)
    parser.add_argument("--ff", type=int, default=3200)
    parser.add_argument("--experts", type=int, default=4)
    parser.add_argument("--top-k", type=int, default=2)
    parser.add_argument("--tokens", type=int, nargs="+", default=[100, 302, 3200])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--dispatches", nargs="+", default=list(DISPATCHES))
    parser.add_argument(
        "--train-max-tokens", type=int, default=302, help="time training only up to this many tokens"
    )
    args = parser.parse_args()

    moe = build(args.dim, args.ff, args.experts, args.top_k)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; d={args.dim} ff={args.ff} "
        f"N={args.experts} K={args.top_k}; median of {args.reps} (ms)"
    )
    print(f"{'T':>6} {'dispatch':>9} {'inference':>10} {'training':>10} {'max |diff|':>11}")
    for n_tokens in args.tokens:
        x = torch.randn(n_tokens, 1, args.dim)
        moe.dispatch = "sorted"
        with torch.no_grad():
            reference = moe.eval()(x)
        for dispatch in args.dispatches:
            moe.dispatch = dispatch
            moe.eval()
            with torch.no_grad():
                diff = (moe(x) - reference).abs().max().item()
                infer = timed(lambda x=x: moe(x), args.reps)
            train = "-"
            if n_tokens <= args.train_max_tokens:
                moe.train()
                x_grad = x.clone().requires_grad_(True)
                seconds = timed(lambda x_grad=x_grad: moe(x_grad).sum().backward(), args.reps)
                moe.zero_grad(set_to_none=True)
                train = f"{seconds * 1e3:.1f}"
            print(f"{n_tokens:>6} {dispatch:>9} {infer * 1e3:>10.1f} {train:>10} {diff:>11.1e}", flush=True)


if __name__ == "__main__":
    main()
