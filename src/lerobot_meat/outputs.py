"""Output directories that are complete or absent: what every command that writes a dataset or a
checkpoint uses, so an interrupted or failed run never leaves one that looks complete.

The output is written to `<root>.partial` and moved to `<root>` only once the writer is done. An existing
`<root>` is moved aside to `<root>.old` at that last step and removed after, so it survives a failed run, and
a directory named `<root>` is always complete.
"""

import contextlib
import shutil
from collections.abc import Iterator
from pathlib import Path


def refuse_existing(root: Path, overwrite: bool, flag: str = "--overwrite") -> None:
    """Raise FileExistsError for an existing `root` unless `overwrite`."""
    if Path(root).exists() and not overwrite:
        raise FileExistsError(f"{root} already exists; pass {flag} to replace it")


@contextlib.contextmanager
def writing_directory(root: Path) -> Iterator[Path]:
    """The `<root>.partial` directory to write into: moved to `root` if the block ends normally, else removed.

    The directory itself is not created (writers such as `LeRobotDataset.create` want to create it).
    """
    root = Path(root)
    partial = root.with_name(root.name + ".partial")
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
