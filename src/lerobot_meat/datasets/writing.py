"""Writing a LeRobotDataset so that an interrupted run never leaves one that loads as complete.

Used by every command that makes a dataset (the scripted recorder, the converters), on top of
`lerobot_meat.outputs.writing_directory`: the dataset is finalized before its directory is moved into place.
"""

import contextlib
from collections.abc import Iterator
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat.outputs import writing_directory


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
    with writing_directory(root) as partial:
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
                    # Close LeRobot's writers before `writing_directory` removes the directory: they flush
                    # buffered metadata when closed or collected, which would re-create files after it.
                    dataset.clear_episode_buffer()
                    dataset.finalize()
            except Exception:  # the original error is the one to report
                pass
            finally:
                dataset = None  # collected now, not after the directory is gone
            raise
