"""`lerobot-meat-scripted`: record scripted ALOHA or Franka Kitchen demonstrations as a LeRobotDataset."""

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from lerobot_meat.datasets.scripted.aloha import SCRIPTS
from lerobot_meat.datasets.scripted.aloha_recorder import RecordingConfig, record_scripted_dataset
from lerobot_meat.observation import ObservationSpec
from lerobot_meat.tasks import ALOHA_CAMERAS, KITCHEN_CAMERAS, kitchen_task_set

if TYPE_CHECKING:
    from lerobot_meat.datasets.scripted.kitchen_recorder import KitchenRecordingConfig

KITCHEN = "franka_kitchen"  # its script and recorder load the kitchen simulation only when asked for


def build_parser() -> argparse.ArgumentParser:
    """The command's flags, without the checks across them (`parse_args`); the docs' commands are parsed with
    it."""
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-scripted",
        description="Record scripted ALOHA or Franka Kitchen demonstrations as a LeRobotDataset.",
        epilog="exit status: 0 when the dataset is written, 2 for a bad flag or --dataset.root, 130 on "
        "Ctrl-C (nothing is left at --dataset.root, and an existing dataset there is kept)",
    )
    parser.add_argument("--task", required=True, choices=[*sorted(SCRIPTS), KITCHEN])
    # The dataset's own settings are spelled as lerobot-record spells them.
    parser.add_argument(
        "--dataset.root", dest="root", required=True, type=Path, help="where to write the dataset"
    )
    parser.add_argument("--dataset.num_episodes", dest="num_episodes", type=int, default=50)
    default = ObservationSpec()
    parser.add_argument(
        "--cameras",
        default=None,
        help=f"comma-separated, from {','.join(ALOHA_CAMERAS)} (ALOHA, default {','.join(default.cameras)}) "
        f"or {','.join(KITCHEN_CAMERAS)} (Kitchen, default none); or none",
    )
    parser.add_argument("--image-height", type=int, default=default.image_height)
    parser.add_argument("--image-width", type=int, default=default.image_width)
    parser.add_argument(
        "--environment-state", action="store_true", help="also record object poses (Kitchen: always)"
    )
    parser.add_argument(
        "--episode-length", type=int, default=None, help="default: the task's demonstration length"
    )
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument(
        "--only-success", action="store_true", help="keep only episodes that reach the last reward stage"
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing dataset at --dataset.root"
    )
    parser.add_argument("--no-shadows", action="store_true", help="render without shadows (faster on CPU)")
    parser.add_argument(
        "--dataset.repo_id", dest="repo_id", default=None, help="dataset repo id (default: local/<root name>)"
    )
    parser.add_argument(
        "--subtasks",
        default=None,
        help="Kitchen: complete (default; microwave, kettle, light switch, slide cabinet), partial "
        "(microwave, kettle, bottom burner, light switch) or a comma-separated list of subtasks, in order",
    )
    return parser


def parse_args(argv: list[str] | None = None):
    """The recording config of the command line: `RecordingConfig` (ALOHA) or `KitchenRecordingConfig`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.subtasks is not None and args.task != KITCHEN:
        parser.error(f"--subtasks is for --task {KITCHEN} only, got --task {args.task}")
    text = args.cameras if args.cameras is not None else ("none" if args.task == KITCHEN else "top")
    cameras = [] if text.strip().lower() == "none" else [c.strip() for c in text.split(",") if c]
    observation = ObservationSpec(
        cameras=cameras,
        image_height=args.image_height,
        image_width=args.image_width,
        environment_state=args.environment_state or args.task == KITCHEN,
        # Kitchen frames are rendered without shadows: with the model's defaults a frame costs seconds.
        shadows=not args.no_shadows and args.task != KITCHEN,
    )
    try:
        if args.task == KITCHEN:
            from lerobot_meat.datasets.scripted.kitchen_recorder import KitchenRecordingConfig  # noqa: PLC0415

            return KitchenRecordingConfig(
                root=args.root, num_episodes=args.num_episodes, observation=observation,
                episode_length=args.episode_length, seed=args.seed, only_success=args.only_success,
                overwrite=args.overwrite, repo_id=args.repo_id, tasks=kitchen_task_set(args.subtasks),
            )  # fmt: skip
        return RecordingConfig(
            task=args.task, root=args.root, num_episodes=args.num_episodes, observation=observation,
            episode_length=args.episode_length, seed=args.seed, only_success=args.only_success,
            overwrite=args.overwrite, repo_id=args.repo_id,
        )  # fmt: skip
    except (ValueError, FileExistsError) as error:
        parser.error(str(error))


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    cfg = parse_args(argv)
    try:
        record(cfg)
    except KeyboardInterrupt:
        # The recorder has already removed its partial output on the way out; a traceback would add nothing.
        print(
            f"lerobot-meat-scripted: interrupted; nothing was written to {cfg.root} (an existing dataset is "
            "kept)",
            file=sys.stderr,
        )
        return 130
    return 0


def record(cfg: "RecordingConfig | KitchenRecordingConfig") -> None:
    """Record the dataset `cfg` describes and print its summary line."""
    if not isinstance(cfg, RecordingConfig):
        from lerobot_meat.datasets.scripted.kitchen_recorder import record_kitchen_dataset  # noqa: PLC0415

        summary = record_kitchen_dataset(cfg)
        rates = ", ".join(f"{task} {rate:.0%}" for task, rate in summary["subtask_rates"].items())
        print(
            f"{KITCHEN}: {summary['n_success']}/{summary['n_episodes']} scripted episodes completed every "
            f"subtask ({summary['success_rate']:.0%}; {rates}); {summary['n_saved']} saved to {cfg.root}"
        )
        return
    summary = record_scripted_dataset(cfg)
    print(
        f"{summary['task']}: {summary['n_success']}/{summary['n_episodes']} scripted episodes reached the "
        f"last reward stage ({summary['success_rate']:.0%}); {summary['n_saved']} saved to {cfg.root}"
    )


if __name__ == "__main__":
    sys.exit(main())
