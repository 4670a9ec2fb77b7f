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
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class OutputKind:
    """What a command writes, and the files that recognise one: `--overwrite` replaces nothing else."""

    name: str
    markers: tuple[str, ...]


DATASET = OutputKind("LeRobotDataset", ("meta/info.json",))
CHECKPOINT = OutputKind("policy checkpoint", ("config.json", "model.safetensors"))


class OutputConflictError(FileExistsError):
    """The destination overlaps an input, or `--overwrite` would replace something the command did not write.

    A FileExistsError, so every command that already reports an existing destination reports this too.
    """


def _overlap(destination: Path, source: Path) -> str | None:
    """How `destination` and the existing `source` overlap, or None. Compared resolved, so a link or a
    relative spelling of the same folder is caught too."""
    dest, src = destination.resolve(), source.resolve()
    if dest == src:
        return "is"
    if dest in src.parents:
        return "contains"
    if src in dest.parents:
        return "lies inside"
    return None


def _listing(root: Path, limit: int = 5) -> str:
    names = sorted(path.name + ("/" if path.is_dir() else "") for path in root.iterdir())
    shown = ", ".join(names[:limit])
    return f"found {shown}" + (f" and {len(names) - limit} more" if len(names) > limit else "")


def check_outside_inputs(
    destination: Path | str, inputs: Iterable[Path | str | None], flag: str | None = None
) -> None:
    """Refuse an output path (a report file or folder) that is, contains or lies inside an existing input:
    writing there would replace an input or mix the output into it. Inputs that are not local paths (Hub
    ids) are skipped; `flag` names the output's flag in the message.

    Raises:
        OutputConflictError: naming both paths.
    """
    destination = Path(destination)
    named = f"{flag}={destination}" if flag else f"the destination {destination}"
    for source in inputs:
        if source is None or not Path(source).exists():
            continue
        relation = _overlap(destination, Path(source))
        if relation is not None:
            raise OutputConflictError(
                f"{named} {relation} the input {source}; writing there would replace an input or mix the "
                "output into it, so choose a destination outside it"
            )


def check_destination(
    destination: Path,
    kind: OutputKind,
    overwrite: bool,
    inputs: Iterable[Path | str | None] = (),
    flag: str = "--overwrite=true",
) -> None:
    """Refuse, before anything is read or written, a destination that would lose data.

    Replacing `destination` removes it, and writing it creates `<destination>.partial` beside it, so it must
    not be, contain or lie inside any existing input (inputs that are not local paths, such as Hub ids, are
    skipped). An existing destination needs `overwrite`, and even then only one recognised as `kind` by its
    marker files (or an empty folder) is replaced: a folder of other files is the user's, not this command's.

    Raises:
        OutputConflictError: an overlap with an input, or a destination `kind` does not recognise.
        FileExistsError: `destination` exists and `overwrite` is false.
    """
    destination = Path(destination)
    check_outside_inputs(destination, inputs)
    if not destination.exists() and not destination.is_symlink():
        return
    if not overwrite:
        raise FileExistsError(f"{destination} already exists; pass {flag} to replace it")
    if not destination.is_dir():
        raise OutputConflictError(
            f"{destination} is a file, not a {kind.name}; {flag} replaces only a {kind.name} "
            f"(a folder with {' and '.join(kind.markers)}), so remove it yourself or choose another "
            "destination"
        )
    missing = [marker for marker in kind.markers if not (destination / marker).is_file()]
    # An empty folder holds nothing to lose (say, one made ahead of the run).
    if missing and any(destination.iterdir()):
        raise OutputConflictError(
            f"{destination} is not a {kind.name} (no {' or '.join(missing)}; {_listing(destination)}); "
            f"{flag} replaces only a {kind.name}, so remove it yourself or choose another destination"
        )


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
    # Not `<root>.lock`: the harness's executors hold that one around the whole recording command.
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
