"""The job-level units (`record_dataset`, `run_job`), the `Executor` interface and the local executor."""

import dataclasses
import json
from collections.abc import Iterator, Sequence
from pathlib import Path

from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.experiments import execute_plan
from lerobot_meat.experiments.executors import Executor, Job, LocalExecutor, record_dataset, run_job
from lerobot_meat.experiments.plan import Run, parse_plan
from lerobot_meat.experiments.store import (
    DatasetStatus,
    RunStatus,
    RunStore,
    read_run_status,
    write_run_status,
)
from lerobot_meat.machine import Machine, describe_machine

DONE = DatasetStatus("transfer_cube", "done")


def test_run_job_runs_every_stage_and_writes_the_status(tmp_path, plan_dict, fake_clis):
    plan, store, fake = parse_plan(plan_dict), RunStore(tmp_path), fake_clis()
    job = Job(plan, Run("transfer_cube", "meat", 0), store)
    status = run_job(job, DONE, fake)
    assert status.done and status.attempts == 1 and status.skipped_stages == []
    assert set(status.durations_s) == {"train", "eval", "routing"}
    assert (status.policy_type, status.seed, status.eval_seed) == ("meat", 0, 1000)
    assert status.machine == describe_machine()  # where the stages ran, kept with the run
    assert read_run_status(store, job.run) == status
    directory = store.run_dir(job.run)
    commands = json.loads((directory / "commands.json").read_text())
    assert list(commands) == ["train", "eval", "routing"]
    assert commands["train"]["argv"] == fake.calls[0] and commands["train"]["shell"].endswith(
        " ".join(tracking_off_flags())
    )
    assert (directory / "eval_info.json").is_file() and (directory / "train.stderr.log").is_file()


def test_run_job_after_a_failed_recording_runs_nothing(tmp_path, plan_dict, fake_clis):
    fake = fake_clis()
    failed = DatasetStatus("transfer_cube", "failed", error="no episode was saved")
    status = run_job(
        Job(parse_plan(plan_dict), Run("transfer_cube", "act", 0), RunStore(tmp_path)), failed, fake
    )
    assert status.failed_stage == "dataset" and "no episode was saved" in status.error
    assert fake.calls == []


def test_run_job_counts_attempts_and_names_the_failed_stage(tmp_path, plan_dict, fake_clis):
    job = Job(parse_plan(plan_dict), Run("transfer_cube", "meat", 0), RunStore(tmp_path))
    first = run_job(job, DONE, fake_clis(fail={"lerobot-meat-routing": "CUDA error"}))
    assert (first.status, first.failed_stage, first.attempts) == ("failed", "routing", 1)
    assert "CUDA error" in first.error
    second = run_job(job, DONE, fake_clis())
    assert second.done and second.attempts == 2 and second.skipped_stages == ["train", "eval"]
    # the checkpoint is the first attempt's: so is the machine its status names
    trained_on = Machine(host="the-first-machine", cpu="a CPU with AVX-512")
    write_run_status(job.store, job.run, dataclasses.replace(first, machine=trained_on))
    (job.store.run_dir(job.run) / "eval_info.json").unlink()
    third = run_job(job, DONE, fake_clis())
    assert third.done and "train" in third.skipped_stages and "eval" not in third.skipped_stages
    assert third.machine == trained_on and read_run_status(job.store, job.run).machine == trained_on


def test_record_dataset_once_then_skipped(tmp_path, plan_dict, fake_clis):
    plan, store, fake = parse_plan(plan_dict), RunStore(tmp_path), fake_clis()
    status = record_dataset(plan, store, "transfer_cube", fake)
    assert status.done and status.n_saved == 2 and not status.skipped
    written = json.loads(store.dataset_status("transfer_cube").read_text())
    assert written["status"] == "done" and written["machine"]["cpu"] == describe_machine().cpu
    assert (store.dataset_logs("transfer_cube") / "command.txt").read_text().startswith(fake.calls[0][0])
    again = record_dataset(plan, store, "transfer_cube", fake)
    assert again.skipped and again.n_saved == 2 and len(fake.calls) == 1


def test_record_dataset_failure_is_recorded_not_raised(tmp_path, plan_dict, fake_clis):
    store = RunStore(tmp_path)
    fake = fake_clis(fail={"--task=transfer_cube": "RuntimeError: no episode was saved"})
    status = record_dataset(parse_plan(plan_dict), store, "transfer_cube", fake)
    assert not status.done and "no episode was saved" in status.error
    assert json.loads(store.dataset_status("transfer_cube").read_text())["status"] == "failed"


class ReversedExecutor(Executor):
    """Another executor: runs the jobs in reverse order and reports them as they end, as a cluster might."""

    def __init__(self, runner):
        self.runner = runner
        self.received: list[str] = []

    def run(self, jobs: Sequence[Job]) -> Iterator[RunStatus]:
        self.received = [job.id for job in jobs]
        for task in dict.fromkeys(job.run.task for job in jobs):
            dataset = record_dataset(jobs[0].plan, jobs[0].store, task, self.runner)
        for job in reversed(jobs):
            yield run_job(job, dataset, self.runner)


def test_any_executor_gets_only_the_runs_that_need_work(tmp_path, plan_dict, fake_clis):
    plan_dict["seeds"] = [0, 1]
    plan = parse_plan(plan_dict)
    execute_plan(plan, tmp_path, only=["*/act/seed_0"], executor=LocalExecutor(fake_clis(), progress=False))
    executor = ReversedExecutor(fake_clis())
    statuses = execute_plan(plan, tmp_path, executor=executor)
    assert executor.received == [
        "transfer_cube/act/seed_1",
        "transfer_cube/meat/seed_0",
        "transfer_cube/meat/seed_1",
    ]
    assert list(statuses) == [run.id for run in plan.runs()]  # plan order, whatever order jobs ended in
    assert statuses["transfer_cube/act/seed_0"].skipped
    assert all(status.done for status in statuses.values())


def test_local_executor_records_each_tasks_dataset_once_before_its_runs(tmp_path, plan_dict, fake_clis):
    plan_dict.update(tasks=["transfer_cube", "insertion"], seeds=[0, 1])
    plan, fake, lines = parse_plan(plan_dict), fake_clis(), []
    jobs = [Job(plan, run, RunStore(tmp_path)) for run in plan.runs()]
    statuses = list(LocalExecutor(fake, progress=False, log=lines.append).run(jobs))
    assert [status.run for status in statuses] == [job.id for job in jobs]
    names = fake.names()
    assert names.count("lerobot-meat-scripted") == 2
    for task in ("transfer_cube", "insertion"):
        record = next(i for i, cmd in enumerate(fake.calls) if f"--task={task}" in cmd)
        first_train = next(
            i
            for i, cmd in enumerate(fake.calls)
            if Path(cmd[0]).name == "lerobot-train" and f"--dataset.repo_id=local/{task}" in cmd
        )
        assert record < first_train  # a run never starts before its dataset exists
    assert sum(line.startswith("dataset ") for line in lines) == 2


def test_local_executor_logs_failures(tmp_path, plan_dict, fake_clis):
    plan, lines = parse_plan(plan_dict), []
    jobs = [Job(plan, run, RunStore(tmp_path)) for run in plan.runs()]
    executor = LocalExecutor(
        fake_clis(fail={"--policy.type=act": "bad flag"}), progress=False, log=lines.append
    )
    assert [status.done for status in executor.run(jobs)] == [False, True]
    assert any("transfer_cube/act/seed_0: FAILED at train" in line for line in lines)
    assert Path(lines[-1].split("(see ")[1].rstrip(")")).is_dir()
