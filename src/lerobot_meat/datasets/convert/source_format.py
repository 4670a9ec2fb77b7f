"""What a source format is: how to find its episode files, check them, describe and read their frames.

A format's module subclasses `SourceFormat`; `convert.convert` does the rest (checks across episodes,
features of the images, the LeRobotDataset writing), so adding a format is one module (`source_formats()`).
"""

import abc
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class ConversionError(ValueError):
    """Source data that cannot be converted; the message names the file, the dataset and what was expected."""


@dataclass(frozen=True)
class EpisodeInfo:
    """One checked episode file.

    Attributes:
        path: The file.
        length: Frames in the episode.
        cameras: Camera name -> (H, W, 3) of its decoded frames, in the file's order.
        shapes: Non-image dataset name -> per-frame shape, e.g. {"action": (14,)}.
    """

    path: Path
    length: int
    cameras: dict[str, tuple[int, int, int]]
    shapes: dict[str, tuple[int, ...]]


@dataclass(frozen=True)
class ConvertOptions:
    """How to convert, whatever the format.

    Attributes:
        cameras: Cameras to keep, in this order; None keeps every camera of the source.
        image_size: (H, W) to resize every camera to; None keeps the stored size.
        fps: Frames per second of the source; None means the format's default.
        task: The task string of every frame; None means the format's default for the source.
        max_episodes: Convert only the first this many episodes (in the source's order); None: all.
        filter_key: Convert only the episodes a file's named subset lists (robomimic's `mask/<key>`).
        environment_state: Write the object state as `observation.environment_state` where the format has it.
        minari_root: The local Minari root that dataset ids are looked up under (the minari format); None:
            `MINARI_DATASETS_PATH`, else Minari's default.
    """

    cameras: tuple[str, ...] | None = None
    image_size: tuple[int, int] | None = None
    fps: int | None = None
    task: str | None = None
    max_episodes: int | None = None
    filter_key: str | None = None
    environment_state: bool = True
    minari_root: Path | None = None


def vector_feature(shape: tuple[int, ...], names: list[str]) -> dict:
    """A float32 per-frame vector feature; `names` label its entries when it has exactly that many."""
    (size,) = shape
    return {"dtype": "float32", "shape": (size,), "names": list(names) if size == len(names) else None}


def natural_key(path: Path) -> list:
    """Sort key that puts episode_2 before episode_10."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


class SourceFormat(abc.ABC):
    """One on-disk format of demonstrations (one file per episode)."""

    name: str
    description: str
    default_fps: int
    robot_type: str | None = None
    suffixes: tuple[str, ...] = (".hdf5", ".h5")

    def find_episodes(self, source: Path) -> list[Path]:
        """`source` itself when it is a file, else its episode files in natural order."""
        source = Path(source)
        if source.is_file():
            return [source]
        if not source.is_dir():
            raise ConversionError(f"{source}: no such file or directory")
        paths = sorted(
            (p for p in source.iterdir() if p.suffix in self.suffixes and p.is_file()), key=natural_key
        )
        if not paths:
            raise ConversionError(f"{source}: no {'/'.join(self.suffixes)} episode files in this folder")
        return paths

    def default_task(self, source: Path) -> str:
        """The task string when none is given: the source folder's name, as a sentence-free label."""
        source = Path(source)
        return (source if source.is_dir() else source.parent).name or self.name

    def inspect(self, path: Path) -> EpisodeInfo:
        """Open and check one episode file without reading its images; `ConversionError` if it is bad."""
        raise NotImplementedError(f"the {self.name} format implements `episodes`, not `inspect`")

    def episodes(self, path: Path, options: ConvertOptions) -> list[EpisodeInfo]:
        """The checked episodes of one source file: one per file unless a format stores several (then it
        overrides this, and may use `options` to select them)."""
        if options.filter_key is not None:
            raise ConversionError(
                f"{path}: the {self.name} format has no filter keys (got {options.filter_key!r})"
            )
        return [self.inspect(path)]

    @abc.abstractmethod
    def features(self, info: EpisodeInfo) -> dict[str, dict]:
        """LeRobotDataset features of everything but the cameras (those are the converter's)."""

    @abc.abstractmethod
    def frames(self, info: EpisodeInfo, cameras: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        """The episode's frames: feature name -> array, images as stored ((H, W, 3) uint8) under the camera's
        name; raise `ConversionError` for a frame that does not match `info`."""
