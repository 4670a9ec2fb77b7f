"""Convert episode files of any registered format into one LeRobotDataset.

Every episode file is checked first (structure, lengths, NaNs, the same cameras and sizes in every episode),
so bad input is refused before anything is written; then the frames are written through
`datasets.writing.writing_dataset`, so an interrupted conversion leaves no dataset that loads as complete.
"""

import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from lerobot_meat.datasets.convert.source_format import (
    ConversionError,
    ConvertOptions,
    EpisodeInfo,
    SourceFormat,
)
from lerobot_meat.datasets.writing import writing_dataset
from lerobot_meat.observation import IMAGE_KEY_PREFIX
from lerobot_meat.outputs import DATASET, check_destination


@dataclass(frozen=True)
class ConversionSummary:
    """What a conversion wrote, and how fast."""

    source_format: str
    source: str
    destination: str
    repo_id: str
    fps: int
    task: str
    episodes: int
    frames: int
    cameras: list[str]
    image_size: list[int] | None  # (H, W) of the written frames; None without cameras
    video: bool
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")

    def to_dict(self) -> dict:
        return {**asdict(self), "frames_per_second": self.frames_per_second}


def check_episodes(
    infos: Sequence[EpisodeInfo], cameras: tuple[str, ...] | None, resized: bool = False
) -> tuple[str, ...]:
    """The cameras to write, after checking that every episode has them and the same vectors, and, unless
    they are `resized` to one size, at one size."""
    first = infos[0]
    chosen = tuple(first.cameras) if cameras is None else tuple(cameras)
    unknown = [camera for camera in chosen if camera not in first.cameras]
    if unknown:
        raise ConversionError(f"{first.path}: no camera {unknown}; its cameras are {list(first.cameras)}")
    for info in infos[1:]:
        if info.shapes != first.shapes:
            raise ConversionError(
                f"{info.path}: per-frame shapes {info.shapes} differ from {first.path}'s {first.shapes}"
            )
        for camera in chosen:
            if camera not in info.cameras:
                raise ConversionError(f"{info.path}: no camera '{camera}' (the first episode has it)")
            if info.cameras[camera] != first.cameras[camera] and not resized:
                raise ConversionError(
                    f"{info.path}: camera '{camera}' frames are {info.cameras[camera]}; {first.path}'s are "
                    f"{first.cameras[camera]} (every episode must have the same size; --image_height and "
                    "--image_width resize all to one size)"
                )
    return chosen


def _resize(image: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or image.shape[:2] == size:
        return image
    import cv2  # noqa: PLC0415 - OpenCV comes with LeRobot

    return cv2.resize(image, (size[1], size[0]), interpolation=cv2.INTER_AREA)


def _episode_frames(
    source_format: SourceFormat, info: EpisodeInfo, cameras: tuple[str, ...], size
) -> Iterator[dict]:
    try:
        for frame in source_format.frames(info, cameras):
            for camera in cameras:
                frame[IMAGE_KEY_PREFIX + camera] = _resize(frame.pop(camera), size)
            yield frame
    except OSError as error:  # a read that fails in the middle of a file: h5py's message does not name it
        raise ConversionError(f"{info.path}: reading failed ({error})") from error


def _read_ahead(
    source_format: SourceFormat, infos: Sequence[EpisodeInfo], cameras: tuple[str, ...], size, workers: int
) -> Iterator[Iterator[dict]]:
    """Each episode's frames, in order; with `workers`, that many episodes are read and decoded ahead in
    threads (HDF5 reads, JPEG decoding and resizing): up to `workers` + 1 decoded episodes are in memory."""
    if workers <= 0:
        for info in infos:
            yield _episode_frames(source_format, info, cameras, size)
        return
    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        pending: list[Future] = []
        for info in infos:
            pending.append(
                pool.submit(lambda info=info: list(_episode_frames(source_format, info, cameras, size)))
            )
            if len(pending) > workers:
                yield iter(pending.pop(0).result())
        for future in pending:
            yield iter(future.result())
    finally:
        # On an error or an interrupt, do not decode the episodes still queued.
        pool.shutdown(wait=False, cancel_futures=True)


def convert(
    source_format: SourceFormat,
    source: Path,
    destination: Path,
    options: ConvertOptions | None = None,
    repo_id: str | None = None,
    video: bool = False,
    num_workers: int = 0,
    overwrite: bool = False,
    progress: bool = True,
) -> ConversionSummary:
    """Convert the episode file(s) at `source` into a LeRobotDataset at `destination`.

    Args:
        video: Store the cameras as videos (LeRobot's video encoding) instead of images in the parquet files.
        num_workers: Threads that read and decode episodes ahead of the writer, and that write images.

    Raises:
        ConversionError: bad source data, before anything is written where the check can be made up front.
        FileExistsError: `destination` exists and `overwrite` is false.
        OutputConflictError: `destination` is, contains or lies inside `source`, or `overwrite` would replace
            a folder that is not a LeRobotDataset.
    """
    start = time.perf_counter()
    options = options or ConvertOptions()
    destination = Path(destination)
    check_destination(destination, DATASET, overwrite, inputs=(source, options.minari_root))
    paths = source_format.find_episodes(source)
    infos = [
        info
        for path in tqdm(paths, desc="checking", unit="file", disable=not progress)
        for info in source_format.episodes(path, options)
    ][: options.max_episodes]
    if not infos:
        raise ConversionError(f"{source}: no episodes to convert")
    cameras = check_episodes(infos, options.cameras, resized=options.image_size is not None)
    size = options.image_size
    features = source_format.features(infos[0])
    for camera in cameras:
        height, width = size or infos[0].cameras[camera][:2]
        features[IMAGE_KEY_PREFIX + camera] = {
            "dtype": "video" if video else "image",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        }
    fps = options.fps or source_format.default_fps
    task = options.task or source_format.default_task(source)
    repo_id = repo_id or f"local/{destination.name}"
    total = sum(info.length for info in infos)
    with (
        writing_dataset(
            destination,
            repo_id,
            fps,
            features,
            source_format.robot_type,
            video,
            image_writer_threads=num_workers,
        ) as dataset,
        tqdm(
            total=total, desc=f"converting {len(infos)} episodes", unit="frame", disable=not progress
        ) as bar,
    ):
        for index, frames in enumerate(_read_ahead(source_format, infos, cameras, size, num_workers)):
            for frame in frames:
                dataset.add_frame({**frame, "task": task})
                bar.update()
            bar.set_postfix(episode=index + 1)
            dataset.save_episode()
    first_size = (size or infos[0].cameras[cameras[0]][:2]) if cameras else None
    return ConversionSummary(
        source_format=source_format.name,
        source=str(source),
        destination=str(destination),
        repo_id=repo_id,
        fps=fps,
        task=task,
        episodes=len(infos),
        frames=total,
        cameras=list(cameras),
        image_size=list(first_size) if first_size else None,
        video=video,
        seconds=time.perf_counter() - start,
    )
