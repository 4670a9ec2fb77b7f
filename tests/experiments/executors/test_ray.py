"""The Ray executor on a real local Ray cluster (2 CPUs, started once for this module).

Most tests run the plan's commands as fake CLIs (`fake_clis.py`: real processes, started through the
executor's own runner, that sleep and write what the real CLIs write), so that a 2-core machine can show
parallel runs and kill drivers mid-plan in seconds; one slow test runs the real LeRobot CLIs.
"""

import importlib.util
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from functools import partial
from pathlib import Path

import pytest
import ray  # the `ray` extra, which `make test` installs

from helpers import process_alive
from lerobot_meat.experiments import LocalExecutor, execute_plan, parse_plan, write_results
from lerobot_meat.experiments.cli import RUN, main, make_executor
from lerobot_meat.experiments.executors import ExecutorError, Job
from lerobot_meat.experiments.executors.locks import directory_lock
from lerobot_meat.experiments.executors.ray import RayExecutor, _take_startable, ctrl_c_flag
from lerobot_meat.experiments.store import RunStore

FAKE_CLIS_PATH = Path(__file__).with_name("fake_clis.py")


def load_fake_clis():
    spec = importlib.util.spec_from_file_location("fake_ray_clis", FAKE_CLIS_PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    ray.cloudpickle.register_pickle_by_value(module)  # workers cannot import a test file by name
    return module


@ray.remote(num_cpus=1)
def warm_up() -> None:
    import lerobot_meat.experiments.executors.ray  # noqa: F401

    time.sleep(2)  # holds its CPU, so the other call runs on the other worker


@pytest.fixture(scope="module")
def cluster():
    """One local Ray cluster for the module: 2 CPUs, no dashboard; yields its address."""
    context = ray.init(
        address="local",  # a new cluster, whatever RAY_ADDRESS or an earlier `ray start` left behind
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        configure_logging=False,
    )
    # Both workers import the package now (seconds each under load), so that the tests' jobs start together.
    ray.get([warm_up.remote() for _ in range(2)])
    yield context.address_info["address"]
    ray.shutdown()


@pytest.fixture
def fake_plan(tmp_path, plan_dict) -> Path:
    plan_dict["seeds"] = [0, 1]
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    return path


def read_events(path: Path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines()] if path.exists() else []


def statuses(out: Path) -> dict[str, dict]:
    return {
        str(path.parent.relative_to(out / "runs")): json.loads(path.read_text())
        for path in sorted((out / "runs").glob("*/*/*/status.json"))
    }


# --- without a cluster ------------------------------------------------------------------------------------
def test_missing_ray_gives_the_install_hint(tmp_path, fake_plan, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, as when not installed
    out = tmp_path / "out"
    out.mkdir()
    assert main(["run", f"--plan={fake_plan}", "--executor.type=ray", f"--output_dir={out}"]) == 2
    assert 'pip install "lerobot_policy_meat[ray]"' in capsys.readouterr().err
    assert list(out.iterdir()) == []


def test_a_bad_ray_address_fails_fast_with_a_clear_message(tmp_path, fake_plan, capsys):
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    out = tmp_path / "out"
    out.mkdir()
    start = time.monotonic()
    argv = ["run", f"--plan={fake_plan}", "--executor.type=ray", f"--output_dir={out}"]
    assert main([*argv, f"--executor.ray_address=127.0.0.1:{port}"]) == 2
    assert time.monotonic() - start < 15
    assert f"no Ray cluster answers at --executor.ray_address=127.0.0.1:{port} (" in capsys.readouterr().err
    assert main([*argv, "--executor.ray_address=head-node"]) == 2
    assert "is not an address: give HOST:PORT" in capsys.readouterr().err
    assert list(out.iterdir()) == []


def test_the_output_dir_must_be_absolute_and_exist(tmp_path, fake_plan, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["run", f"--plan={fake_plan}", "--executor.type=ray"]
    assert main([*argv, "--output_dir=relative/out"]) == 2
    assert "--output_dir=relative/out is relative; the Ray executor needs an absolute path" in (
        capsys.readouterr().err
    )
    assert main([*argv, f"--output_dir={tmp_path / 'missing'}"]) == 2
    assert "does not exist; create it on the shared storage first" in capsys.readouterr().err
    assert not (tmp_path / "relative").exists() and not (tmp_path / "missing").exists()


def test_ray_flags_need_the_ray_executor_and_bad_values_are_refused(tmp_path, fake_plan, capsys):
    argv = ["run", f"--plan={fake_plan}", f"--output_dir={tmp_path}"]
    assert main([*argv, "--executor.gpus_per_run=1", "--executor.max_parallel=2"]) == 2
    assert capsys.readouterr().err == (
        "lerobot-meat-experiment run: error: --executor.gpus_per_run, --executor.max_parallel need "
        "--executor.type=ray (or executor.type: ray in the plan)\n"
    )
    assert main([*argv, "--executor.type=ray", "--executor.max_parallel=0"]) == 2
    assert "--executor.max_parallel must be >= 1, got 0" in capsys.readouterr().err
    assert main([*argv, "--executor.type=slurm"]) == 2
    assert "--executor.type must be one of ['local', 'ray'], got 'slurm'" in capsys.readouterr().err
    with pytest.raises(ExecutorError, match="cpus_per_run must be > 0"):
        RayExecutor(cpus_per_run=0)


def test_the_plans_executor_section_is_used_and_the_flags_override_it(plan_dict):
    plan_dict["executor"] = {"type": "ray", "cpus_per_run": 2, "max_parallel": 3}
    plan_dict["train"]["device"] = "cuda"
    plan = parse_plan(plan_dict)
    executor = make_executor(plan, RUN.parse(["--plan=plan.yaml"]))
    assert isinstance(executor, RayExecutor)
    assert (executor.cpus_per_run, executor.max_parallel, executor.address) == (2, 3, None)
    job = Job(plan, plan.runs()[0], RunStore(Path("/shared")))
    assert executor._gpus(job) == 1.0  # a CUDA plan reserves a GPU per run unless told otherwise
    argv = ["--plan=plan.yaml", "--executor.max_parallel=1", "--executor.gpus_per_run=0.5"]
    executor = make_executor(plan, RUN.parse(argv))
    assert (executor.cpus_per_run, executor.max_parallel, executor._gpus(job)) == (2, 1, 0.5)
    local = make_executor(plan, RUN.parse(["--plan=plan.yaml", "--executor.type=local"]))
    assert isinstance(local, LocalExecutor)


def test_a_ctrl_c_that_something_swallowed_is_still_seen_by_the_driver():
    before = signal.getsignal(signal.SIGINT)
    with ctrl_c_flag() as interrupted:
        assert not interrupted.is_set()
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs at the next bytecode
        except KeyboardInterrupt:
            pass  # as Ray's wait may do with the interrupt raised inside it
        assert interrupted.is_set()
    assert signal.getsignal(signal.SIGINT) is before


class Bar:
    def set_postfix(self, counts, **more):
        self.shown = {**counts, **more}


def test_the_bar_counts_a_job_as_running_once_a_worker_took_its_lock(tmp_path, plan_dict):
    plan, store = parse_plan(plan_dict), RunStore(tmp_path)
    started, waiting = (Job(plan, run, store) for run in plan.runs())
    submitted = {started.id: time.time() - 10, waiting.id: time.time() - 10}
    with directory_lock(store.run_lock(started.run)):
        bar = Bar()
        RayExecutor._show(bar, {"done": 3, "failed": 1}, [started, waiting], submitted, held=2)
    assert bar.shown == {"done": 3, "failed": 1, "running": 1, "queued": 3}


def test_a_job_that_starts_from_another_runs_checkpoint_waits_for_that_run(tmp_path, plan_dict):
    plan_dict["models"]["meat"]["start_from"] = "act"
    plan, store = parse_plan(plan_dict), RunStore(tmp_path)
    act, meat = (Job(plan, run, store) for run in plan.runs())
    ready = deque([(meat, "dataset"), (act, "dataset")])
    unfinished = {act.id, meat.id}
    assert _take_startable(ready, unfinished) == (act, "dataset")
    assert _take_startable(ready, unfinished) is None  # meat waits while act runs
    unfinished.discard(act.id)
    assert _take_startable(ready, unfinished) == (meat, "dataset") and not ready


# --- on the cluster ---------------------------------------------------------------------------------------
def test_runs_go_in_parallel_record_once_and_a_failure_stops_nothing(cluster, tmp_path, plan_dict):
    fakes = load_fake_clis()
    plan_dict["seeds"] = [0, 1]
    plan_dict["models"]["broken"] = {"type": "act", "flags": {"no_such_field": 1}}
    plan, out, events, lines = parse_plan(plan_dict), tmp_path / "out", tmp_path / "events", []
    out.mkdir()
    factory = partial(fakes.FakeCLIRunner, sleep_s=2.0, events=str(events))
    executor = RayExecutor(runner_factory=factory, progress=False, log=lines.append)
    result = execute_plan(plan, out, executor=executor)

    assert list(result) == [run.id for run in plan.runs()]
    failed = {run for run, status in result.items() if not status.done}
    assert failed == {"transfer_cube/broken/seed_0", "transfer_cube/broken/seed_1"}
    on_disk = statuses(out)
    assert on_disk["transfer_cube/broken/seed_0"]["failed_stage"] == "train"
    assert "no field 'no_such_field'" in on_disk["transfer_cube/broken/seed_0"]["error"]  # the stderr tail
    assert all(on_disk[run]["status"] == "done" for run in result if run not in failed)
    assert (out / "runs/transfer_cube/meat/seed_1/routing/table3.json").is_file()  # where local puts it

    log = read_events(events)
    assert not [event for event in log if event[1] == "collision"]
    starts = [event for event in log if event[1] == "start"]
    assert [event[2] for event in starts].count("lerobot-meat-scripted") == 1
    first_train = min(float(event[0]) for event in starts if event[2] == "lerobot-train")
    recorded = next(float(event[0]) for event in log if event[1:3] == ["end", "lerobot-meat-scripted"])
    assert recorded <= first_train
    # Two CPUs, one per run: some two commands of different runs overlap in time.
    spans = {}
    for stamp, kind, _name, directory, pid in log:
        spans.setdefault(pid, [directory, None, None])[1 if kind == "start" else 2] = float(stamp)
    overlap = [(a, b) for a in spans.values() for b in spans.values() if a[0] != b[0] and a[1] < b[1] < a[2]]
    assert overlap, "no two runs ran at the same time"
    assert sum(line.endswith("(train, eval, routing)") for line in lines) == 2
    assert "transfer_cube/broken/seed_1: FAILED at train" in " ".join(lines)

    # The same plan through the local executor with the same fake CLIs aggregates to the same tables.
    local = tmp_path / "local"
    with directory_lock(tmp_path / ".lock") as fd:
        runner = fakes.FakeCLIRunner(fd, sleep_s=0.0, events=str(tmp_path / "local_events"))
        execute_plan(plan, local, executor=LocalExecutor(runner, progress=False, log=lambda _: None))
    tables = [write_results(plan, root).to_dict() for root in (out, local)]
    assert tables[0]["tasks"]["transfer_cube"]["table1"]["meat"]["seeds"] == [0, 1]
    assert tables[0]["tasks"] == tables[1]["tasks"]
    failed_runs = [[status["run"] for status in table["failed"]] for table in tables]
    assert failed_runs[0] == failed_runs[1] == sorted(failed)


@pytest.mark.host_line
@pytest.mark.slow  # a new worker starts for the retry, importing the package
def test_a_lost_worker_is_retried_by_ray_and_its_run_finishes(cluster, tmp_path, plan_dict):
    """The worker running a job is SIGKILLed mid-train (as the OOM killer or a lost node would): Ray runs the
    task again, which waits for the lock until the orphaned command is gone, and finishes the run."""
    fakes = load_fake_clis()
    plan, out, events = parse_plan(plan_dict), tmp_path / "out", tmp_path / "events"
    out.mkdir()
    victim = out / "runs" / "transfer_cube" / "meat" / "seed_0"

    def kill_the_worker() -> None:
        wait_for(
            lambda: any(e[1:4] == ["start", "lerobot-train", str(victim)] for e in read_events(events)),
            60,
            "the victim's training",
        )
        os.kill(int((victim / ".lock").read_text().split()[1]), signal.SIGKILL)  # "host pid time"

    killer = threading.Thread(target=kill_the_worker)
    killer.start()
    factory = partial(fakes.FakeCLIRunner, sleep_s=2.0, events=str(events))
    executor = RayExecutor(runner_factory=factory, progress=False, log=lambda _: None)
    result = execute_plan(plan, out, executor=executor)
    killer.join()
    assert all(status.done for status in result.values()), result
    log = read_events(events)
    trains = [e for e in log if e[1:4] == ["start", "lerobot-train", str(victim)]]
    ends = [e for e in log if e[1:4] == ["end", "lerobot-train", str(victim)]]
    assert (len(trains), len(ends)) == (2, 1)  # the killed attempt never finished; the retry did
    assert not [event for event in log if event[1] == "collision"]
    assert json.loads((victim / "status.json").read_text())["attempts"] == 1  # the lost one wrote nothing


def test_max_parallel_one_runs_the_jobs_one_at_a_time(cluster, tmp_path, plan_dict):
    fakes = load_fake_clis()
    plan_dict["seeds"] = [0, 1]
    plan, out, events = parse_plan(plan_dict), tmp_path / "out", tmp_path / "events"
    out.mkdir()
    factory = partial(fakes.FakeCLIRunner, sleep_s=0.2, events=str(events))
    executor = RayExecutor(max_parallel=1, runner_factory=factory, progress=False, log=lambda _: None)
    assert all(status.done for status in execute_plan(plan, out, executor=executor).values())
    log = read_events(events)
    runs = [event[3] for event in log if event[1] == "start" and event[2] != "lerobot-meat-scripted"]
    assert len(runs) == 10  # 2 x (train, eval) for act, 2 x (train, eval, routing) for meat
    assert len([run for run, _ in itertools.groupby(runs)]) == 4, "two runs were interleaved"


def start_driver(plan: Path, out: Path, address: str, events: Path, sleep_s: float) -> subprocess.Popen:
    """`fake_clis.py --drive`: a driver process connected to the module's cluster, running fake CLIs."""
    argv = [sys.executable, str(FAKE_CLIS_PATH), "--drive", str(plan), str(out), address, str(sleep_s)]
    return subprocess.Popen(
        [*argv, str(events)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ
    )


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.2)


def writers_alive(events: Path) -> list[int]:
    """Fake CLI processes that started and are still alive."""
    started = [int(event[4]) for event in read_events(events) if event[1] == "start"]
    return [pid for pid in started if process_alive(pid)]


@pytest.mark.host_line
@pytest.mark.slow  # two driver processes, each importing the package and connecting to the cluster
@pytest.mark.parametrize("kill", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_a_killed_driver_loses_nothing_and_a_rerun_finishes_the_plan(cluster, tmp_path, fake_plan, kill):
    out, events = tmp_path / "out", tmp_path / "events"
    out.mkdir()
    driver = start_driver(fake_plan, out, cluster, events, sleep_s=5.0)  # runs outlast the signal
    done = lambda: [run for run, status in statuses(out).items() if status["status"] == "done"]  # noqa: E731
    wait_for(lambda: done() and writers_alive(events), 120, "a finished run while others still run")
    driver.send_signal(kill)
    output = driver.communicate(timeout=60)[0]
    assert driver.returncode != 0, output
    # Cancelled or orphaned, no command of the killed driver goes on writing.
    wait_for(lambda: not writers_alive(events), 30, "the killed driver's commands to die")
    before = statuses(out)
    finished = [run for run, status in before.items() if status["status"] == "done"]
    assert finished and len(finished) < 4
    for run in before:
        if before[run]["status"] == "done":  # a run marked done is complete
            assert (out / "runs" / run / "eval_info.json").is_file()
    events_before = len(read_events(events))

    rerun = start_driver(fake_plan, out, cluster, events, sleep_s=0.2)
    output = rerun.communicate(timeout=180)[0]
    assert rerun.returncode == 0, output
    after = statuses(out)
    assert len(after) == 4 and all(status["status"] == "done" for status in after.values())
    for run in finished:
        assert after[run] == before[run]  # not redone: same attempt, same timestamps
    log = read_events(events)
    assert not [event for event in log if event[1] == "collision"], "two processes wrote one directory"
    rerun_starts = [event for event in log[events_before:] if event[1] == "start"]
    assert not {str(out / "runs" / run) for run in finished} & {event[3] for event in rerun_starts}
    assert "lerobot-meat-scripted" not in {event[2] for event in rerun_starts}  # the dataset was complete


@pytest.mark.host_line
@pytest.mark.slow
def test_the_tiny_plan_runs_in_parallel_through_the_real_clis(cluster, tmp_path, plan_dict, capsys):
    # One seed: ACT's and MEAT's runs side by side on the cluster's 2 CPUs (queueing is the fake CLIs' test).
    path, out = tmp_path / "plan.json", tmp_path / "out"
    path.write_text(json.dumps(plan_dict))
    out.mkdir()
    argv = ["run", f"--plan={path}", "--executor.type=ray", f"--output_dir={out}", "--progress=false"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "2 runs: 2 done (0 skipped" in printed and printed.count(": done in ") == 2

    on_disk = statuses(out)
    ids = {f"transfer_cube/{model}/seed_0" for model in ("act", "meat")}
    assert set(on_disk) == ids and all(status["status"] == "done" for status in on_disk.values()), on_disk
    for run in ids:  # where the local executor puts them
        directory = out / "runs" / run
        assert (directory / "train/checkpoints/last/pretrained_model/config.json").is_file()
        assert json.loads((directory / "eval_info.json").read_text())["per_task"]
        assert (directory / "routing" / "table3.json").is_file() == ("/meat/" in run)
    spans = sorted((status["started_at"], status["finished_at"]) for status in on_disk.values())
    assert any(later[0] < earlier[1] for earlier, later in itertools.pairwise(spans)), spans  # in parallel

    results = json.loads((out / "results.json").read_text())
    assert results["tasks"]["transfer_cube"]["table1"]["meat"]["seeds"] == [0]
    assert "meat" in results["tasks"]["transfer_cube"]["table3"] and results["failed"] == []
    assert "Table 1" in (out / "results.md").read_text()
