"""`lerobot-meat-chunk-error`: held-out prediction error by chunk position, and its comparison across models.

    lerobot-meat-chunk-error measure --policy.path=outputs/train/act/checkpoints/last/pretrained_model \\
        --dataset.root=data/heldout --output=outputs/act_seed0_chunk_error.json

    lerobot-meat-chunk-error compare --baseline=act --output-dir=outputs/chunk_error \\
        act=act_seed0.json,act_seed1.json meat=meat_seed0.json,meat_seed1.json

The held-out dataset is recorded like the training data but on other seeds (`lerobot-meat-scripted
--seed=200000 ...`). Flags follow the lab's style: LeRobot's concepts keep LeRobot's dotted names, the
command's own options are dashed.
"""

import argparse
import json
import sys
from pathlib import Path

from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-chunk-error",
        description="Held-out L1 error of predicted action chunks by position.",
        epilog="exit status: 0 when the output is written, 2 for a bad flag, path or an output that is, "
        "contains or lies inside an input (one line), 130 on Ctrl-C (measure writes nothing then).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    measure = commands.add_parser("measure", help="measure one checkpoint on a held-out dataset")
    measure.add_argument("--policy.path", dest="policy_path", required=True, help=".../pretrained_model")
    measure.add_argument("--dataset.root", dest="dataset_root", required=True, type=Path)
    measure.add_argument(
        "--dataset.repo_id", dest="dataset_repo_id", default=None, help="default local/<root>"
    )
    measure.add_argument(
        "--dataset.phase_column", dest="phase_column", default=None, help="default: phase_index if present"
    )
    measure.add_argument("--episodes", type=int, default=None, help="the first N episodes (default all)")
    measure.add_argument("--batch-size", type=int, default=32)
    measure.add_argument("--device", default="cpu")
    measure.add_argument("--output", required=True, type=Path, help="the chunk-error JSON to write")
    compare = commands.add_parser("compare", help="compare models over their training seeds")
    compare.add_argument("models", nargs="+", help="MODEL=FILE[,FILE...]: one chunk-error JSON per seed")
    compare.add_argument("--baseline", required=True, help="the model every other model is compared with")
    compare.add_argument("--output-dir", required=True, type=Path)
    return parser


def _parse_models(parser: argparse.ArgumentParser, items: list[str]) -> dict[str, list[ChunkErrors]]:
    models = {}
    for item in items:
        name, sep, files = item.partition("=")
        if not sep or not name or not files:
            parser.error(f"models are given as MODEL=FILE[,FILE...], got {item!r}")
        paths = [Path(f) for f in files.split(",") if f]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            parser.error(f"chunk-error file(s) of {name!r} not found: {missing}")
        try:
            models[name] = [ChunkErrors.load(p) for p in paths]
        except (ValueError, json.JSONDecodeError) as error:
            parser.error(str(error))
    return models


def _check_outside_inputs(parser: argparse.ArgumentParser, output: Path, inputs: list, flag: str) -> None:
    try:
        check_outside_inputs(output, inputs, flag)
    except OutputConflictError as error:
        parser.error(str(error))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _run(parser, args)
    except KeyboardInterrupt:
        print("lerobot-meat-chunk-error: interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.command == "measure":
        from lerobot_meat.evaluation.chunk_error import measure_chunk_errors
        from lerobot_meat.routing.sources import PolicyPathError, load_policy

        if not (args.dataset_root / "meta" / "info.json").is_file():
            parser.error(f"--dataset.root={args.dataset_root} holds no LeRobotDataset (no meta/info.json)")
        _check_outside_inputs(parser, args.output, [args.policy_path, args.dataset_root], "--output")
        try:
            loaded = load_policy(args.policy_path, device=args.device, policy_type=None)
        except PolicyPathError as error:
            parser.error(str(error))
        repo_id = args.dataset_repo_id or f"local/{args.dataset_root.name}"
        errors = measure_chunk_errors(
            loaded, repo_id, args.dataset_root, args.episodes, args.batch_size, args.phase_column
        )
        errors.save(args.output)
        thirds = ", ".join(f"{k} {v:.4f}" for k, v in errors.by_third().items())
        print(f"{args.policy_path}: held-out L1 {errors.overall():.4f} ({thirds}) -> {args.output}")
        return

    from lerobot_meat.evaluation.chunk_error_report import (
        chunk_error_table,
        plot_decoder_usage,
        plot_error_by_position,
        to_dict,
        to_markdown,
    )

    inputs = [Path(f) for item in args.models for f in item.partition("=")[2].split(",") if f]
    _check_outside_inputs(parser, args.output_dir, inputs, "--output-dir")
    models = _parse_models(parser, args.models)
    if args.baseline not in models:
        parser.error(f"--baseline={args.baseline} is not one of the models {sorted(models)}")
    pairs = [(name, args.baseline) for name in models if name != args.baseline]
    try:
        table = chunk_error_table(models, pairs)
    except ValueError as error:
        parser.error(str(error))
    out = args.output_dir
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunk_error.json").write_text(json.dumps(to_dict(table), indent=2))
    text = to_markdown(table.models, table.differences)
    (out / "chunk_error.md").write_text(text)
    plot_error_by_position(models, out / "chunk_error_by_position.png")
    for name, runs in models.items():
        plot_decoder_usage(
            runs, out / f"decoder_usage_{name}.png", title=f"{name}: decoder routing by position"
        )
    sys.stdout.write(text)


if __name__ == "__main__":
    sys.exit(main())
