"""The run store and the status records."""

import json
from pathlib import Path

from lerobot_meat.experiments.plan import Run
from lerobot_meat.experiments.store import (
    DatasetStatus,
    RunStatus,
    RunStore,
    read_dataset_status,
    read_run_status,
    write_json,
    write_run_status,
)
from lerobot_meat.machine import describe_machine

RUN = Run("transfer_cube", "meat", 42)
# A status.json as a finished run of the harness wrote it; such runs must still count as done.
FINISHED = {
    "run": "transfer_cube/meat/seed_42",
    "task": "transfer_cube",
    "model": "meat",
    "policy_type": "meat",
    "seed": 42,
    "eval_seed": 100000,
    "started_at": "2026-12-13T10:00:00+00:00",
    "attempts": 1,
    "durations_s": {"train": 812.3, "eval": 95.1, "routing": 20.4},
    "skipped_stages": [],
    "status": "done",
    "finished_at": "2026-12-13T10:15:28+00:00",
}


def test_the_layout_of_runs_and_datasets():
    store = RunStore(Path("/out"))
    assert store.run_dir(RUN) == Path("/out/runs/transfer_cube/meat/seed_42")
    assert store.checkpoint(RUN) == Path(
        "/out/runs/transfer_cube/meat/seed_42/train/checkpoints/last/pretrained_model"
    )
    assert store.dataset_root("insertion") == Path("/out/data/insertion")
    assert store.dataset_status("insertion") == Path("/out/data/insertion.status.json")
    assert store.dataset_logs("insertion") == Path("/out/data/insertion.logs")
    assert (store.plan_file, store.results_json, store.results_md) == tuple(
        Path("/out") / name for name in ("plan.json", "results.json", "results.md")
    )


def test_a_finished_run_is_read_back_as_done_and_rewritten_unchanged(tmp_path):
    store = RunStore(tmp_path)
    store.run_dir(RUN).mkdir(parents=True)
    (store.run_dir(RUN) / "status.json").write_text(json.dumps(FINISHED))
    status = read_run_status(store, RUN)
    assert status.done and status.durations_s["train"] == 812.3 and not status.skipped
    write_run_status(store, RUN, status)
    assert json.loads((store.run_dir(RUN) / "status.json").read_text()) == FINISHED


def test_a_status_keeps_the_machine_it_ran_on(tmp_path):
    store = RunStore(tmp_path)
    store.run_dir(RUN).mkdir(parents=True)
    machine = describe_machine()
    write_run_status(store, RUN, RunStatus(run=RUN.id, status="done", machine=machine))
    written = json.loads((store.run_dir(RUN) / "status.json").read_text())
    assert written["machine"]["vector_flags"] == machine.vector_flags
    assert read_run_status(store, RUN).machine == machine
    dataset = {"task": "insertion", "status": "done", "machine": written["machine"]}
    assert DatasetStatus.from_dict(dataset).machine == machine
    assert "machine" not in RunStatus(run=RUN.id, status="done").to_dict()  # none known: nothing written
    for unknown in (None, "AMD EPYC", []):
        assert RunStatus.from_dict({**FINISHED, "machine": unknown}).machine is None


def test_a_failed_status_keeps_where_and_why():
    status = RunStatus(run=RUN.id, status="failed", failed_stage="eval", error="boom")
    assert not status.done
    assert RunStatus.from_dict(status.to_dict()) == status
    assert {"failed_stage": "eval", "error": "boom"}.items() <= status.to_dict().items()
    assert "skipped" not in status.to_dict()  # a property of one invocation, never written


def test_missing_or_unreadable_statuses_read_as_none(tmp_path):
    store = RunStore(tmp_path)
    assert read_run_status(store, RUN) is None
    store.run_dir(RUN).mkdir(parents=True)
    (store.run_dir(RUN) / "status.json").write_text('{"run": "trunc')
    assert read_run_status(store, RUN) is None
    assert read_dataset_status(store, "transfer_cube") is None


def test_hand_written_statuses_need_only_the_status(tmp_path):
    store = RunStore(tmp_path)
    store.run_dir(RUN).mkdir(parents=True)
    (store.run_dir(RUN) / "status.json").write_text('{"status": "failed", "error": "x", "extra": 1}')
    assert read_run_status(store, RUN) == RunStatus(run=RUN.id, status="failed", error="x")
    store.dataset_status("insertion").parent.mkdir(parents=True)
    store.dataset_status("insertion").write_text('{"status": "done", "n_saved": 50}')
    assert read_dataset_status(store, "insertion") == DatasetStatus("insertion", "done", n_saved=50)


def test_write_json_replaces_the_file_whole(tmp_path):
    path = tmp_path / "status.json"
    path.write_text("old")
    write_json(path, {"a": Path("/x")})
    assert json.loads(path.read_text()) == {"a": "/x"}
    assert [p.name for p in tmp_path.iterdir()] == ["status.json"]  # no temporary file left behind
