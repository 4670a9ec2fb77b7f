"""`lerobot-meat-upcycle --act.path=... --output-dir=...`: a MEAT checkpoint from a trained ACT checkpoint."""

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_meat.upcycling.checkpoint import upcycle_checkpoint
from lerobot_meat.upcycling.upcycle import UpcyclingError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-upcycle",
        description="Sparse upcycling: every ACT weight kept, each routed expert initialized from ACT's FFN. "
        "Fine-tune the result with lerobot-train --policy.path=<output dir>.",
        epilog="exit status: 0 when the checkpoint is written; 2 for a bad flag, an --act.path that is not "
        "an ACT checkpoint or does not load, or an --output-dir that exists (without --overwrite), overlaps "
        "--act.path or is not a policy checkpoint; 130 on Ctrl-C (no --output-dir is left, an existing one "
        "is kept)",
    )
    parser.add_argument(
        "--act.path", dest="act_path", required=True, help="ACT checkpoint dir or Hub repo id"
    )
    parser.add_argument(
        "--output-dir", type=Path, required=True, help="the MEAT checkpoint directory to write"
    )
    parser.add_argument("--policy.n_experts", dest="n_experts", type=int, default=None)
    parser.add_argument("--policy.top_k", dest="top_k", type=int, default=None)
    parser.add_argument(
        "--policy.n_shared_experts", dest="n_shared_experts", type=int, default=None,
        help="1 (default): ACT's FFN stays as the shared expert; 0: the routed experts replace it",
    )  # fmt: skip
    parser.add_argument("--policy.moe_layers", dest="moe_layers", default=None, help="e.g. [encoder,decoder]")
    parser.add_argument("--policy.load_balancing", dest="load_balancing", default=None)
    parser.add_argument(
        "--policy.router_aux_loss_coef", dest="router_aux_loss_coef", type=float, default=None
    )
    parser.add_argument(
        "--policy.aux_free_bias_update_rate", dest="aux_free_bias_update_rate", type=float, default=None
    )
    parser.add_argument("--noise-std", type=float, default=0.0, help="relative noise on the routed experts")
    parser.add_argument("--seed", type=int, default=0, help="seeds the routers and the noise")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --output-dir")
    return parser


# MEAT's options an upcycled checkpoint may set (the rest of its config is the ACT checkpoint's).
MEAT_FLAGS = (
    "n_experts", "top_k", "n_shared_experts", "moe_layers", "load_balancing", "router_aux_loss_coef",
    "aux_free_bias_update_rate",
)  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    options = {name: getattr(args, name) for name in MEAT_FLAGS if getattr(args, name) is not None}
    if "moe_layers" in options:
        # [encoder,decoder] as typed, or ["encoder", "decoder"] as JSON (as the experiment harness writes it)
        names = (name.strip().strip("'\"") for name in options["moe_layers"].strip("[]").split(","))
        options["moe_layers"] = [name for name in names if name]
    try:
        out = upcycle_checkpoint(
            args.act_path,
            args.output_dir,
            args.overwrite,
            noise_std=args.noise_std,
            seed=args.seed,
            **options,
        )
    except (UpcyclingError, ValueError, FileExistsError) as error:
        print(f"lerobot-meat-upcycle: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lerobot-meat-upcycle: interrupted; nothing was written to {args.output_dir}", file=sys.stderr)
        return 130
    print(f"MEAT checkpoint upcycled from {args.act_path}: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
