"""Writing a LeRobotDataset so that an interrupted run never leaves one that loads as complete.

Used by every command that makes a dataset (the scripted recorder, the converters): the dataset is written
to `<root>.partial` and renamed to `<root>` only once it is finalized; on any error or interrupt the partial
directory is removed.
"""

import contextlib
import shutil
from collections.abc import Iterator
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def refuse_existing(root: Path, overwrite: bool, flag: str = "--overwrite") -> None:
    """Raise FileExistsError for an existing `root` unless `overwrite`."""
    if Path(root).exists() and not overwrite:
        raise FileExistsError(f"{root} already exists; pass {flag} to replace it")


@contextlib.contextmanager
def quiet_datasets_progress() -> Iterator[None]:
    """Hide the `datasets` library's "Map" bars while writing: they would interleave with ours."""
    from datasets.utils import logging as datasets_logging  # noqa: PLC0415

    was_enabled = datasets_logging.is_progress_bar_enabled()
    datasets_logging.disable_progress_bar()
    try:
        yield
    finally:
        if was_enabled:
            datasets_logging.enable_progress_bar()


@contextlib.contextmanager
def writing_dataset(
    root: Path,
    repo_id: str,
    fps: int,
    features: dict,
    robot_type: str | None = None,
    use_videos: bool = False,
    image_writer_threads: int = 0,
) -> Iterator[LeRobotDataset]:
    """A new LeRobotDataset at `<root>.partial`, finalized and moved to `root` when the block ends normally.

    Files the caller writes into `dataset.root` inside the block (e.g. a summary) move with it. An existing
    `root` is replaced only at that last step, so it survives a failed run.
    """
    root = Path(root)
    partial = root.with_name(root.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    dataset = None
    try:
        with quiet_datasets_progress():
            dataset = LeRobotDataset.create(
                repo_id,
                fps=fps,
                features=features,
                root=partial,
                robot_type=robot_type,
                use_videos=use_videos,
                image_writer_threads=image_writer_threads,
            )
            yield dataset
            dataset.finalize()
    except BaseException:
        try:
            if dataset is not None:
                # Close LeRobot's writers first: they flush buffered metadata when closed or collected,
                # which would re-create files after the directory is removed.
                dataset.clear_episode_buffer()
                dataset.finalize()
        except Exception:  # the original error is the one to report
            pass
        finally:
            del dataset
            shutil.rmtree(partial, ignore_errors=True)
        raise
    _replace(root, partial)


def _replace(root: Path, complete: Path) -> None:
    """Move the complete dataset to `root`. An existing `root` is moved aside to `<root>.old` first and
    removed last, so an interrupt at any point leaves a complete dataset, the old or the new one, under one of
    the three names; a directory named `root` is always complete."""
    if not root.exists():
        complete.rename(root)
        return
    old = root.with_name(root.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    root.rename(old)
    complete.rename(root)
    shutil.rmtree(old)
