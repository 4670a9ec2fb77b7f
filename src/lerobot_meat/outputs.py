"""Output directories that are complete or absent: what every command that writes a dataset or a
checkpoint uses, so an interrupted or failed run never leaves one that looks complete.

The output is written to `<root>.partial` and moved to `<root>` only once the writer is done. An existing
`<root>` is moved aside to `<root>.old` at that last step and removed after, so it survives a failed run, and
a directory named `<root>` is always complete.

One writer per root at a time: a second one (say, two harness processes recording the same dataset) would
delete and refill the first one's `<root>.partial` under it, so it is refused while `<root>.partial.lock` is
held.
"""

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


def refuse_existing(root: Path, overwrite: bool, flag: str = "--overwrite") -> None:
    """Raise FileExistsError for an existing `root` unless `overwrite`."""
    if Path(root).exists() and not overwrite:
        raise FileExistsError(f"{root} already exists; pass {flag} to replace it")


class OutputInUseError(RuntimeError):
    """Another process is writing the same output directory."""


def _lock_the_current_file(lock: Path, root: Path) -> int:
    """A descriptor of the file now at `lock`, holding its `flock`; raise OutputInUseError if it is held.

    A finishing writer unlinks the file while it still holds it, so a descriptor opened just before that can
    get the lock of a file no longer at `lock` while a later writer locks a new one there: the lock is kept
    only if the locked file is still the one at the path, else it is taken again.
    """
    import fcntl  # noqa: PLC0415

    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputInUseError(
                f"{root} is being written by another process (it holds {lock}); "
                "wait for it to finish or stop it"
            ) from None
        locked = os.fstat(fd)
        try:
            current = os.stat(lock)
        except FileNotFoundError:
            current = None
        if current is not None and (current.st_dev, current.st_ino) == (locked.st_dev, locked.st_ino):
            return fd
        os.close(fd)


@contextlib.contextmanager
def exclusive_writer(root: Path) -> Iterator[None]:
    """Hold `<root>.partial.lock` for the block, or raise OutputInUseError at once if another writer holds it.

    The lock is an advisory `flock`: the kernel releases it when its holder exits, crashed or not, so a dead
    writer never blocks the next one. Where `fcntl` is missing (Windows) nothing is locked.
    """
    try:
        import fcntl  # noqa: F401, PLC0415
    except ImportError:
        yield
        return
    # Not `<root>.lock`: the Ray executor holds that one around the whole recording command.
    lock = root.with_name(root.name + ".partial.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    fd = _lock_the_current_file(lock, root)
    try:
        yield
    finally:
        # Unlinked while still held, so no stale lock file is left beside the output.
        lock.unlink(missing_ok=True)
        os.close(fd)


@contextlib.contextmanager
def writing_directory(root: Path) -> Iterator[Path]:
    """The `<root>.partial` directory to write into: moved to `root` if the block ends normally, else removed.

    The directory itself is not created (writers such as `LeRobotDataset.create` want to create it). Raises
    OutputInUseError while another process writes the same `root`.
    """
    root = Path(root)
    partial = root.with_name(root.name + ".partial")
    with exclusive_writer(root):
        shutil.rmtree(partial, ignore_errors=True)
        try:
            yield partial
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise
        if not root.exists():
            partial.rename(root)
            return
        old = root.with_name(root.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        root.rename(old)
        partial.rename(root)
        shutil.rmtree(old)
