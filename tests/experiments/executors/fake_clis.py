"""Fake CLIs for the executors' tests, real processes started through the executors' `LockedRunner`.

`python fake_clis.py NAME --flag=value ...` stands for the CLI NAME (lerobot-meat-scripted, lerobot-train,
lerobot-eval, lerobot-meat-routing): it sleeps, then writes what the real one would. While it runs it holds
a lock on the directory it writes (a run directory, or the task's dataset) and appends `start` / `end`
lines to an events file; finding that lock taken means two processes write one directory at once, and it
writes a `collision` line. `--policy.no_such_field=...` fails like lerobot-train on an unknown field.

`python fake_clis.py --drive PLAN OUT ADDRESS SLEEP EVENTS` is a driver: it runs the plan on the Ray
cluster at ADDRESS with these fake CLIs (so that a test can kill it).

Imported by the tests by path; `FakeCLIRunner` is shipped to Ray workers by value.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from pathlib import Path

SCRIPT = str(Path(__file__).resolve())


class FakeCLIRunner:
    """A runner factory's product: the real command line, but the program replaced by this script."""

    def __init__(self, lock_fd: int, sleep_s: float = 0.5, events: str = ""):
        from lerobot_meat.experiments.executors.locks import LockedRunner

        self.locked = LockedRunner(lock_fd)
        self.sleep_s, self.events = sleep_s, events

    def __call__(self, cmd, stdout, stderr, timeout):
        fake = [sys.executable, SCRIPT, Path(cmd[0]).name, *cmd[1:]]
        return self.locked([*fake, f"--fake.sleep={self.sleep_s}", f"--fake.events={self.events}"], stdout,
                           stderr, timeout)  # fmt: skip


def _event(events: str, *words: object) -> None:
    with open(events, "a") as file:
        file.write(" ".join(str(word) for word in (time.time(), *words)) + "\n")


def fake_cli(name: str, argv: list[str]) -> int:
    args = dict(arg.lstrip("-").split("=", 1) for arg in argv if "=" in arg)
    events, sleep_s = args.pop("fake.events"), float(args.pop("fake.sleep"))
    if "policy.no_such_field" in args:
        print("draccus.utils.ParsingError: no field 'no_such_field' in ACTConfig", file=sys.stderr)
        return 1
    output = Path(args["dataset.root"] if name == "lerobot-meat-scripted" else args["output_dir"])
    guarded = output.parent / f"{output.name}.writer" if name == "lerobot-meat-scripted" else output.parent
    guarded.mkdir(parents=True, exist_ok=True)
    writer = os.open(guarded / ".writer", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(writer, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        _event(events, "collision", name, guarded, os.getpid())
        fcntl.flock(writer, fcntl.LOCK_EX)
    _event(events, "start", name, guarded, os.getpid())
    time.sleep(sleep_s)
    if name == "lerobot-meat-scripted":
        output.mkdir(parents=True, exist_ok=True)
        summary = {"task": args["task"], "n_episodes": 2, "n_success": 2, "n_saved": 2, "success_rate": 1.0}
        (output / "scripted_summary.json").write_text(json.dumps(summary))
    elif name == "lerobot-train":
        checkpoint = output / "checkpoints" / "last" / "pretrained_model"
        output.mkdir(parents=True)  # like lerobot-train: refuses an existing directory
        checkpoint.mkdir(parents=True)
        (checkpoint / "config.json").write_text("{}")
    elif name == "lerobot-eval":
        output.mkdir(parents=True)
        info = {"per_task": [{"task_group": "aloha", "metrics": {"max_rewards": [4.0, 1.0]}}], "overall": {}}
        (output / "eval_info.json").write_text(json.dumps(info))
    elif name == "lerobot-meat-routing":
        output.mkdir(parents=True)
        row = {"variant": "MEAT", "normalized_entropy": 0.9, "effective_experts": 3.5, "kl_to_uniform": 0.1}
        (output / "table3.json").write_text(json.dumps([row]))
    _event(events, "end", name, guarded, os.getpid())
    return 0


def drive(plan_path: str, output_dir: str, address: str, sleep_s: str, events: str) -> int:
    from functools import partial

    from lerobot_meat.experiments import execute_plan, load_plan
    from lerobot_meat.experiments.executors.ray import RayExecutor

    factory = partial(FakeCLIRunner, sleep_s=float(sleep_s), events=events)
    log = partial(print, flush=True)
    executor = RayExecutor(address, runner_factory=factory, progress=False, log=log)
    statuses = execute_plan(load_plan(plan_path), output_dir, executor=executor)
    return 0 if all(status.done for status in statuses.values()) else 1


if __name__ == "__main__":
    if sys.argv[1] == "--drive":
        sys.exit(drive(*sys.argv[2:]))
    sys.exit(fake_cli(sys.argv[1], sys.argv[2:]))
