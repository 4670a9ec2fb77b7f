"""`lerobot-meat-convert FORMAT SRC DST`: demonstrations in another format -> a LeRobotDataset."""

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_meat.datasets.convert import ConversionError, ConvertOptions, get_source_format, source_formats
from lerobot_meat.datasets.convert.convert import convert


def build_parser() -> argparse.ArgumentParser:
    listing = "\n".join(
        f"  {name:<12} {source_format.description}" for name, source_format in source_formats().items()
    )
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-convert",
        description="Convert demonstrations (one file per episode, or robomimic's one file of demos) into a "
        "LeRobotDataset for lerobot-train.",
        epilog=f"formats:\n{listing}\n\nSRC is one episode file or a folder of them (natural order: "
        "episode_2 before episode_10); a robomimic SRC is its one HDF5 file of demos (docs/robomimic.md). "
        "A minari SRC is a dataset id (D4RL/kitchen/complete-v2) or a dataset folder (docs/kitchen.md). "
        "docs/converters.md has the formats in full.\n\nexit status: 0 when DST is written; 2 for bad "
        "source data, a bad flag, or a DST that exists (without --overwrite), overlaps SRC or is not a "
        "LeRobotDataset; 130 on Ctrl-C (no DST is left, and an existing one is kept).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "format", metavar="FORMAT", choices=list(source_formats()), help="the source format (see below)"
    )
    parser.add_argument("source", type=Path, help="an episode file or a folder of episode files")
    parser.add_argument("destination", type=Path, help="the LeRobotDataset root to write")
    parser.add_argument("--dataset.repo_id", dest="repo_id", default=None, help="default: local/<DST name>")
    parser.add_argument("--fps", type=int, default=None, help="the source's rate (default: the format's)")
    parser.add_argument(
        "--cameras", default=None, help="comma-separated cameras to keep (default: all); none"
    )
    parser.add_argument(
        "--image-height", type=int, default=None, help="resize every camera (with --image-width)"
    )
    parser.add_argument("--image-width", type=int, default=None)
    parser.add_argument(
        "--task", default=None, help="the task string of every frame (default: SRC's folder name)"
    )
    parser.add_argument("--max-episodes", type=int, default=None, help="convert only the first N episodes")
    parser.add_argument(
        "--filter-key", default=None, help="convert only a file's named subset (robomimic: train, valid)"
    )
    parser.add_argument(
        "--no-environment-state",
        dest="environment_state",
        action="store_false",
        help="do not write observation.environment_state (robomimic: the `object` observation)",
    )
    parser.add_argument(
        "--minari-root",
        type=Path,
        default=None,
        help="where minari looks up a dataset id SRC (default: $MINARI_DATASETS_PATH or ~/.minari/datasets)",
    )
    parser.add_argument("--video", action="store_true", help="store cameras as videos rather than images")
    parser.add_argument("--num-workers", type=int, default=0, help="threads reading and decoding ahead")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing DST")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def options_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> ConvertOptions:
    if (args.image_height is None) != (args.image_width is None):
        parser.error("--image-height and --image-width go together")
    for name in ("image_height", "image_width", "fps", "max_episodes"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.num_workers < 0:
        parser.error(f"--num-workers must be >= 0, got {args.num_workers}")
    cameras = None
    if args.cameras is not None:
        names = [name.strip() for name in args.cameras.split(",")]
        cameras = () if names == ["none"] else tuple(name for name in names if name)
    size = (args.image_height, args.image_width) if args.image_height is not None else None
    return ConvertOptions(
        cameras=cameras,
        image_size=size,
        fps=args.fps,
        task=args.task,
        max_episodes=args.max_episodes,
        filter_key=args.filter_key,
        environment_state=args.environment_state,
        minari_root=args.minari_root,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    options = options_from_args(args, parser)
    try:
        summary = convert(
            get_source_format(args.format),
            args.source,
            args.destination,
            options,
            repo_id=args.repo_id,
            video=args.video,
            num_workers=args.num_workers,
            overwrite=args.overwrite,
            progress=not args.no_progress,
        )
    except (ConversionError, FileExistsError) as error:
        print(f"lerobot-meat-convert: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # The partial output is already removed on the way out; a traceback would add nothing.
        print(
            f"lerobot-meat-convert: interrupted; nothing was written to {args.destination}", file=sys.stderr
        )
        return 130
    print(json.dumps(summary.to_dict(), indent=1))
    print(
        f"{summary.episodes} episodes, {summary.frames} frames -> {summary.destination} "
        f"({summary.frames_per_second:.0f} frames/s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
