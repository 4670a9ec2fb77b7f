"""`lerobot-meat-bench` / `python -m lerobot_meat.bench`: flags -> settings -> run -> Markdown and JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from lerobot_meat.bench.models import DiffusionUnavailableError, check_models_importable
from lerobot_meat.bench.records import BenchmarkRun, TargetVerdict
from lerobot_meat.bench.report import PerformanceTargets, evaluate_targets, markdown_report
from lerobot_meat.bench.run import run_benchmark
from lerobot_meat.bench.settings import MODEL_NAMES, OPTIMIZERS, BenchmarkSettings, quick_settings

# The project's performance targets, as docs/benchmarks.md states them.
DEFAULT_TARGETS = PerformanceTargets(layer_max=1.10, policy_max=1.10, diffusion_min=16.0)

# Flags whose value, when given, overrides the settings field of the same name.
_PLAIN_OVERRIDES = (
    "batch_size",
    "repetitions",
    "warmup",
    "act_select_steps",
    "layer_repetitions",
    "optimizer",
    "threads",
    "seed",
)
_TUPLE_OVERRIDES = ("layer_batches", "image_size", "cameras", "models")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-bench",
        description="Benchmark MEAT against ACT, a FLOP-matched dense ACT and Diffusion Policy, and the MoE "
        "layer against the dense FFN of equal active FLOPs.",
        epilog="exit status: 0 when the tables are printed (and written), 2 for a bad flag or a model whose "
        "extra is missing (one line, before any timing), 130 on Ctrl-C (nothing written).",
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
    parser.add_argument("--optimizer", choices=OPTIMIZERS, default=None)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch.set_num_threads (default: PyTorch's)"
    )
    parser.add_argument(
        "--models",
        nargs="+",
        choices=MODEL_NAMES,
        default=None,
        help="which models (default: all; diffusion needs LeRobot's diffusion extra from LeRobot 0.6 on, "
        'pip install "lerobot[diffusion]")',
    )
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
    targets = parser.add_argument_group("performance targets (the verdict table; docs/benchmarks.md)")
    targets.add_argument(
        "--layer-target",
        type=float,
        default=DEFAULT_TARGETS.layer_max,
        help="MoE layer / dense layer, at most (default %(default)s)",
    )
    targets.add_argument(
        "--policy-target",
        type=float,
        default=DEFAULT_TARGETS.policy_max,
        help="MEAT / FLOP-matched dense ACT, chunk and training step, at most (default %(default)s)",
    )
    targets.add_argument(
        "--diffusion-target",
        type=float,
        default=DEFAULT_TARGETS.diffusion_min,
        help="Diffusion Policy / MEAT chunk latency, at least (default %(default)s)",
    )
    return parser


def settings_from_args(args: argparse.Namespace) -> BenchmarkSettings:
    """Settings from parsed CLI arguments: --quick starts from `quick_settings`, explicit flags override."""
    overrides: dict[str, Any] = {"device": args.device}
    for name in _PLAIN_OVERRIDES:
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    for name in _TUPLE_OVERRIDES:
        if getattr(args, name) is not None:
            overrides[name] = tuple(getattr(args, name))
    overrides["run_policies"] = not args.layer
    overrides["run_layer"] = not args.no_layer
    overrides["progress"] = not args.no_progress
    overrides["profile"] = args.profile
    overrides["lerobot_cuda_flags"] = not args.no_lerobot_cuda_flags
    return quick_settings(**overrides) if args.quick else BenchmarkSettings(**overrides)


def targets_from_args(args: argparse.Namespace) -> PerformanceTargets:
    return PerformanceTargets(
        layer_max=args.layer_target, policy_max=args.policy_target, diffusion_min=args.diffusion_target
    )


def write_outputs(
    run: BenchmarkRun, verdicts: list[TargetVerdict], report: str, output: Path | None, markdown: Path | None
) -> None:
    """The JSON to `output`, the Markdown to `markdown` (default: next to the JSON, as .md)."""
    if output is not None:
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(json.dumps(run.to_dict(verdicts), indent=2, default=str) + "\n")
    markdown = markdown or (output.with_suffix(".md") if output is not None else None)
    if markdown is not None:
        markdown.parent.mkdir(parents=True, exist_ok=True)
        markdown.write_text(report + "\n")


def main(argv: list[str] | None = None) -> int:
    """Run, print the Markdown tables, optionally write JSON / Markdown files."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(args)
        check_models_importable(settings)
    except (ValueError, DiffusionUnavailableError) as error:
        parser.error(str(error))
    if args.output and args.markdown and args.output.resolve() == args.markdown.resolve():
        parser.error(f"--output and --markdown name one file ({args.output}): one would replace the other")
    try:
        run = run_benchmark(settings)
    except KeyboardInterrupt:
        print("lerobot-meat-bench: interrupted; nothing was written", file=sys.stderr)
        return 130
    verdicts = evaluate_targets(run, targets_from_args(args))
    report = markdown_report(run, verdicts)
    print(report)
    write_outputs(run, verdicts, report, args.output, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
