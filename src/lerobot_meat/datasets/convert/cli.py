"""`lerobot-meat-convert`: demonstrations in another format -> a LeRobotDataset.

    lerobot-meat-convert --format=aloha-hdf5 --source=recordings/ --dataset.root=data/aloha \\
        --cameras='[cam_high]' --image_height=240 --image_width=320
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_meat.command_line import Command, CommandError, DatasetRecordConfig
from lerobot_meat.datasets.convert import ConversionError, ConvertOptions, get_source_format, source_formats
from lerobot_meat.datasets.convert.convert import convert


@dataclass
class ConvertDatasetConfig(DatasetRecordConfig):
    """The LeRobotDataset to write: lerobot-record's `--dataset.*` flags, with the first episodes only."""

    num_episodes: int | None = None  # convert only the first N episodes of --source (default: all)
    video: bool = False  # store the cameras as videos rather than images
    # the task string of every frame, as lerobot-record's (default: the source's folder name)
    single_task: str | None = None


@dataclass
class ConvertConfig:
    format: str  # the source format (listed above)
    source: Path  # an episode file or a folder of them; robomimic: its HDF5 of demos; minari: an id or folder
    dataset: ConvertDatasetConfig = field(default_factory=ConvertDatasetConfig)
    fps: int | None = None  # the source's rate (default: the format's)
    cameras: list[str] | None = None  # the cameras to keep, in order (default: all); '[]' keeps none
    image_height: int | None = None  # resize every camera (with --image_width)
    image_width: int | None = None
    filter_key: str | None = None  # convert only a file's named subset (robomimic: train, valid)
    environment_state: bool = True  # write observation.environment_state (robomimic: its `object` state)
    minari_root: Path | None = None  # where a minari dataset id is looked up (default: $MINARI_DATASETS_PATH)
    num_workers: int = 0  # threads reading and decoding ahead
    overwrite: bool = False  # replace an existing dataset at --dataset.root
    progress: bool = True  # show progress bars

    def __post_init__(self) -> None:
        if self.format not in source_formats():
            raise ValueError(f"--format must be one of {list(source_formats())}, got {self.format!r}")
        if (self.image_height is None) != (self.image_width is None):
            raise ValueError("--image_height and --image_width go together")
        for name in ("image_height", "image_width", "fps"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"--{name} must be >= 1, got {value}")
        if self.num_workers < 0:
            raise ValueError(f"--num_workers must be >= 0, got {self.num_workers}")

    def options(self) -> ConvertOptions:
        size = None if self.image_height is None else (self.image_height, self.image_width)
        return ConvertOptions(
            cameras=None if self.cameras is None else tuple(self.cameras),
            image_size=size,
            fps=self.fps,
            task=self.dataset.single_task,
            max_episodes=self.dataset.num_episodes,
            filter_key=self.filter_key,
            environment_state=self.environment_state,
            minari_root=self.minari_root,
        )


def convert_dataset(config: ConvertConfig) -> None:
    """Write the dataset and print its summary (JSON, then one line)."""
    try:
        summary = convert(
            get_source_format(config.format),
            config.source,
            config.dataset.root,
            config.options(),
            repo_id=config.dataset.resolved_repo_id(),
            video=config.dataset.video,
            num_workers=config.num_workers,
            overwrite=config.overwrite,
            progress=config.progress,
        )
    except (ConversionError, FileExistsError) as error:
        raise CommandError(str(error)) from error
    print(json.dumps(summary.to_dict(), indent=1))
    print(
        f"{summary.episodes} episodes, {summary.frames} frames -> {summary.destination} "
        f"({summary.frames_per_second:.0f} frames/s)"
    )


def _description() -> str:
    listing = "\n".join(f"  {name:<12} {fmt.description}" for name, fmt in source_formats().items())
    return (
        "Convert demonstrations (one file per episode, or robomimic's one file of demos) into a "
        f"LeRobotDataset for lerobot-train.\n\nformats (--format):\n{listing}\n\n"
        "--source is one episode file or a folder of them (natural order: episode_2 before episode_10); a "
        "robomimic --source is its one HDF5 file of demos (docs/robomimic.md); a minari --source is a "
        "dataset id (D4RL/kitchen/complete-v2) or a dataset folder (docs/kitchen.md). docs/converters.md has "
        "the formats in full."
    )


COMMAND = Command(
    prog="lerobot-meat-convert",
    config_class=ConvertConfig,
    run=convert_dataset,
    description=_description(),
    exit_status="exit status: 0 when --dataset.root is written; 2 for a bad flag, bad source data, or a "
    "--dataset.root that exists (without --overwrite=true), overlaps --source or is not a LeRobotDataset "
    "(one line); 130 on Ctrl-C (nothing is left at --dataset.root, and an existing dataset there is kept).",
    # The partial output is already removed on the way out; a traceback would add nothing.
    interrupted="interrupted; nothing was written to --dataset.root (an existing dataset there is kept)",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
