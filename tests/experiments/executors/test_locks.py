"""The locks that keep two processes from writing one run directory or one dataset (`executors.locks`), and
the local executor under them: two `run` processes on one output directory wait for each other."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from helpers import process_alive
from lerobot_meat.experiments import LocalExecutor, execute_plan, parse_plan
from lerobot_meat.experiments.executors import record_dataset
from lerobot_meat.experiments.executors.locks import LockedRunner, LockTimeoutError, directory_lock
from lerobot_meat.experiments.plan import Run
from lerobot_meat.experiments.store import RunStore


def test_a_directory_lock_is_exclusive_and_held_by_the_commands_it_is_passed_to(tmp_path):
    lock = tmp_path / ".lock"
    with directory_lock(lock) as fd:
        with pytest.raises(LockTimeoutError, match="is still locked after 1 s"), directory_lock(lock, 1.0):
            pass
        # A command holding the lock outlives the job's own descriptor.
        child = subprocess.Popen(["sleep", "30"], pass_fds=(fd,))
    try:
        with pytest.raises(LockTimeoutError), directory_lock(lock, 1.0):
            pass
    finally:
        child.kill()
        child.wait()
    with directory_lock(lock, 1.0):
        pass  # free once the command is gone


@pytest.mark.host_line
@pytest.mark.slow  # the stand-in process imports the package: seconds on a loaded 2-core machine
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_command_dies_with_the_process_that_started_it(tmp_path):
    """A stand-in executor starts `sleep` through `LockedRunner` and is SIGKILLed: the sleep must go."""
    pid_file = tmp_path / "pid"
    code = f"""
import os, sys
from pathlib import Path
from lerobot_meat.experiments.executors.locks import LockedRunner, directory_lock
with directory_lock(Path({str(tmp_path / ".lock")!r})) as fd:
    cmd = ["sh", "-c", "echo $$ > {pid_file}; exec sleep 60"]
    LockedRunner(fd)(cmd, Path(os.devnull), Path(os.devnull), None)
"""
    starter = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.monotonic() + 30
    while not (pid_file.exists() and pid_file.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.1)
    command = int(pid_file.read_text())
    starter.kill()
    starter.wait()
    deadline = time.monotonic() + 10
    while process_alive(command) and time.monotonic() < deadline:
        time.sleep(0.1)
    survived = process_alive(command)
    if survived:
        os.kill(command, signal.SIGKILL)
    assert not survived, "the command outlived the process that started it"
    with directory_lock(tmp_path / ".lock", 5.0):
        pass


def test_the_local_executor_runs_commands_under_the_jobs_lock_by_default():
    assert LocalExecutor(progress=False).runner_factory is LockedRunner


def test_a_run_another_process_holds_fails_at_lock_and_keeps_its_files(tmp_path, plan_dict, fake_clis):
    plan, store, fake = parse_plan(plan_dict), RunStore(tmp_path), fake_clis()
    held = Run("transfer_cube", "act", 0)
    theirs = store.run_dir(held) / "train" / "checkpoint_being_written"
    theirs.mkdir(parents=True)
    executor = LocalExecutor(fake, progress=False, log=lambda _: None, lock_wait_s=1.0)
    with directory_lock(store.run_lock(held)):  # the other process, mid-training
        statuses = execute_plan(plan, tmp_path, executor=executor)
    act, meat = statuses["transfer_cube/act/seed_0"], statuses["transfer_cube/meat/seed_0"]
    assert (act.status, act.failed_stage) == ("failed", "lock")
    assert f"still locked after 1 s by process {os.getpid()} on " in act.error
    assert meat.done  # the plan goes on
    assert theirs.is_dir(), "a stage removed what the process holding the lock was writing"
    assert not (store.run_dir(held) / "status.json").exists()  # the status is the holder's to write
    assert not [cmd for cmd in fake.calls if "--policy.type=act" in cmd]


def test_a_run_waits_for_the_run_whose_checkpoint_it_starts_from(tmp_path, plan_dict, fake_clis):
    """Upcycling reads ACT's final checkpoint: while another process still writes ACT's run, MEAT's waits."""
    plan_dict["models"]["meat"]["start_from"] = "act"
    plan, store = parse_plan(plan_dict), RunStore(tmp_path)
    execute_plan(plan, tmp_path, only=["*/act/*"], executor=LocalExecutor(fake_clis(), progress=False))
    fake = fake_clis()
    executor = LocalExecutor(fake, progress=False, log=lambda _: None, lock_wait_s=1.0)
    with directory_lock(store.run_lock(Run("transfer_cube", "act", 0))):  # ACT's run is being redone
        meat = execute_plan(plan, tmp_path, only=["*/meat/*"], executor=executor)["transfer_cube/meat/seed_0"]
    assert (meat.status, meat.failed_stage) == ("failed", "lock") and "act/seed_0/.lock" in meat.error
    assert fake.calls == [] and not (store.run_dir(Run("transfer_cube", "meat", 0)) / "status.json").exists()
    # Once ACT's run is free, MEAT's goes on to its first stage (which the fake CLIs do not model further).
    meat = execute_plan(plan, tmp_path, only=["*/meat/*"], executor=executor)["transfer_cube/meat/seed_0"]
    assert meat.failed_stage == "upcycle"


def test_a_dataset_being_recorded_elsewhere_is_waited_for_and_not_recorded_again(
    tmp_path, plan_dict, fake_clis
):
    plan, store = parse_plan(plan_dict), RunStore(tmp_path)
    ours, theirs = fake_clis(), fake_clis()
    result, lines, waiting = {}, [], threading.Event()

    def log(line: str) -> None:
        lines.append(line)
        if "is locked by" in line:
            waiting.set()

    def run_plan() -> None:
        executor = LocalExecutor(ours, progress=False, log=log)
        result.update(execute_plan(plan, tmp_path, executor=executor))

    with directory_lock(store.dataset_lock("transfer_cube")):  # the other process starts recording
        second = threading.Thread(target=run_plan)
        second.start()
        assert waiting.wait(timeout=60), "the second process did not find the dataset's lock taken"
        assert ours.calls == [], "a run started while its dataset was still being recorded"
        record_dataset(plan, store, "transfer_cube", theirs)
    second.join(timeout=60)
    assert not second.is_alive() and all(status.done for status in result.values())
    assert ours.names().count("lerobot-meat-scripted") == 0  # found complete once the lock came free
    assert theirs.names() == ["lerobot-meat-scripted"]
    assert json.loads(store.dataset_status("transfer_cube").read_text())["status"] == "done"
    assert f"transfer_cube.lock is locked by process {os.getpid()} on " in lines[0]
    assert lines[0].endswith("waiting as long as it takes")


def test_a_lock_file_names_its_holder(tmp_path):
    lock = RunStore(tmp_path).run_lock(Run("transfer_cube", "meat", 0))
    with directory_lock(lock):
        host, pid, _started = lock.read_text().split()
    assert int(pid) == os.getpid() and host
