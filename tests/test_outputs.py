"""Output directories are complete or absent: a failed write keeps the old one, a finished one replaces it."""

import pytest

from lerobot_meat.outputs import DATASET, OutputInUseError, check_destination, writing_directory


def test_a_failed_write_leaves_the_existing_output_and_no_partial(tmp_path):
    root = tmp_path / "out"
    root.mkdir()
    (root / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt), writing_directory(root) as partial:
        partial.mkdir()
        (partial / "new.txt").write_text("half")
        raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and (root / "old.txt").read_text() == "old"


def test_a_finished_write_replaces_the_output_and_cleans_up(tmp_path):
    root = tmp_path / "out"
    root.mkdir()
    (root / "old.txt").write_text("old")
    with writing_directory(root) as partial:
        partial.mkdir()
        (partial / "new.txt").write_text("new")
        assert not (root / "new.txt").exists()  # nothing appears at root before the end
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and [p.name for p in root.iterdir()] == ["new.txt"]
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        check_destination(root, DATASET, overwrite=False)


def test_overwrite_replaces_only_what_the_command_writes_and_never_an_input(tmp_path):
    root = tmp_path / "out"
    (root / "meta").mkdir(parents=True)
    check_destination(tmp_path / "new", DATASET, overwrite=False, inputs=[tmp_path / "new" / "missing"])
    refused = r"out is not a LeRobotDataset \(no meta/info.json; found meta/\)"
    with pytest.raises(FileExistsError, match=refused):
        check_destination(root, DATASET, overwrite=True)
    (root / "meta" / "info.json").write_text("{}")
    check_destination(root, DATASET, overwrite=True, inputs=[None, "user/repo"])
    (tmp_path / "file").write_text("")
    with pytest.raises(FileExistsError, match="file is a file, not a LeRobotDataset"):
        check_destination(tmp_path / "file", DATASET, overwrite=True)
    link = tmp_path / "link"
    link.symlink_to(root)
    with pytest.raises(FileExistsError, match=f"the destination {link} is the input {root}"):
        check_destination(link, DATASET, overwrite=True, inputs=[root])


def test_a_second_writer_of_the_same_output_is_refused_and_the_first_one_finishes(tmp_path):
    root = tmp_path / "out"
    with writing_directory(root) as partial:
        partial.mkdir()
        (partial / "first.txt").write_text("first")
        refused = pytest.raises(OutputInUseError, match=r"out is being written by another process")
        with refused, writing_directory(root):
            pass
        assert (partial / "first.txt").exists()  # the refused writer did not clear it
        with writing_directory(tmp_path / "other") as other:  # another output is not blocked
            other.mkdir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other", "out"]
    assert [p.name for p in root.iterdir()] == ["first.txt"]
    with writing_directory(root) as partial:  # the lock is released at the end
        partial.mkdir()


def test_a_writer_that_locked_a_file_just_unlinked_takes_the_lock_again(tmp_path, monkeypatch):
    """The race a finishing writer leaves: B opens the lock file, the holder unlinks it, C creates and locks a
    new one, and only then does B's lock call run, on the unlinked file. B must see C's lock, not its own."""
    import fcntl
    import os

    root = tmp_path / "out"
    lock = tmp_path / "out.partial.lock"
    real_flock = fcntl.flock
    holder_of_the_new_file = []

    def flock_after_a_replacement(fd, operation):
        if not holder_of_the_new_file:
            lock.unlink()
            new_fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            real_flock(new_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            holder_of_the_new_file.append(new_fd)
        real_flock(fd, operation)

    monkeypatch.setattr(fcntl, "flock", flock_after_a_replacement)
    try:
        with pytest.raises(OutputInUseError, match="out is being written"), writing_directory(root):
            pass
    finally:
        os.close(holder_of_the_new_file[0])
    assert not root.exists()
