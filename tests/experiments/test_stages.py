"""The one stage abstraction: skip a complete output, clean a partial one, run, verify."""

import json
import sys
from pathlib import Path

import pytest

from lerobot_meat.experiments.plan import Run, parse_plan
from lerobot_meat.experiments.stages import (
    TIMEOUT_EXIT_CODE,
    Stage,
    StageError,
    dataset_stage,
    run_stages,
    subprocess_runner,
)
from lerobot_meat.experiments.store import RunStore


class Recorder:
    """A command runner that records its calls, writes `files` (path -> text) and exits with `code`."""

    def __init__(self, files: dict[Path, str] | None = None, code: int = 0, stderr: str = ""):
        self.files, self.code, self.stderr = files or {}, code, stderr
        self.calls: list[list[str]] = []

    def __call__(self, cmd, stdout: Path, stderr: Path, timeout) -> int:
        self.calls.append(list(cmd))
        stdout.write_text("")
        stderr.write_text(self.stderr)
        for path, text in self.files.items():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        return self.code


def read_object(path: Path) -> dict:
    data = json.loads(path.read_text())
    if "ok" not in data:
        raise ValueError("incomplete")
    return data


def test_a_complete_output_skips_the_command(tmp_path):
    output = tmp_path / "out" / "result.json"
    output.parent.mkdir()
    output.write_text('{"ok": 1}')
    runner = Recorder()
    result = Stage("step", ["cmd"], output, read_object, (tmp_path / "out",)).run(runner, tmp_path)
    assert result.skipped and result.duration_s is None
    assert runner.calls == [] and output.is_file()  # nothing ran, nothing was cleaned


def test_an_output_that_does_not_verify_is_redone_after_cleaning(tmp_path):
    work = tmp_path / "work"
    (work / "half").mkdir(parents=True)
    (work / "half" / "leftover.bin").write_text("x")
    output = work / "result.json"
    output.write_text('{"partial": true}')  # exists, but not a complete output
    runner = Recorder({output: '{"ok": 1}'})
    stage = Stage("step", ["cmd", "--x"], output, read_object, (work / "half",))
    result = stage.run(runner, tmp_path / "logs")
    assert not result.skipped and result.duration_s is not None
    assert runner.calls == [["cmd", "--x"]]
    assert not (work / "half").exists()
    assert json.loads(output.read_text()) == {"ok": 1}
    assert (tmp_path / "logs" / "step.stdout.log").is_file() and (
        tmp_path / "logs" / "step.stderr.log"
    ).is_file()


def test_cleaning_unlinks_a_linked_partial_output_but_not_its_target(tmp_path):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "keep.txt").write_text("x")
    link = tmp_path / "partial"
    link.symlink_to(target)
    output = tmp_path / "result.json"
    Stage("step", ["cmd"], output, read_object, (link,)).run(Recorder({output: '{"ok": 1}'}), tmp_path)
    assert not link.exists() and (target / "keep.txt").is_file()


def test_a_failing_command_raises_with_its_stderr_tail(tmp_path):
    stage = Stage("train", ["cmd"], tmp_path / "result.json", read_object)
    with pytest.raises(StageError, match=r"train exited with code 3; stderr tail:\nbad flag"):
        stage.run(Recorder(code=3, stderr="bad flag"), tmp_path)


@pytest.mark.parametrize("written", [None, '{"partial": true}'])
def test_a_command_that_exits_0_without_a_valid_output_fails_verification(tmp_path, written):
    output = tmp_path / "result.json"
    runner = Recorder({} if written is None else {output: written})
    with pytest.raises(StageError, match="exited 0 but wrote no valid"):
        Stage("eval", ["cmd"], output, read_object).run(runner, tmp_path)
    assert not Stage("eval", ["cmd"], output, read_object).is_complete()


def test_an_output_written_elsewhere_is_verified_there_and_copied_into_place(tmp_path):
    produced, output = tmp_path / "eval" / "info.json", tmp_path / "info.json"
    stage = Stage("eval", ["cmd"], output, read_object, (tmp_path / "eval",), produced=produced)
    stage.run(Recorder({produced: '{"ok": 2}'}), tmp_path)
    assert json.loads(output.read_text()) == {"ok": 2} and stage.is_complete()
    with pytest.raises(StageError, match="wrote no valid"):
        Stage("eval", ["cmd"], tmp_path / "other.json", read_object, produced=produced).run(
            Recorder({produced: "{}"}), tmp_path
        )
    assert not (tmp_path / "other.json").exists()  # an unverified output is never put in place


def test_a_plans_stages_and_what_proves_them_done(tmp_path, plan_dict):
    plan = parse_plan(plan_dict)
    store = RunStore(tmp_path)
    run = Run("transfer_cube", "meat", 0)
    directory = store.run_dir(run)
    stages = run_stages(plan, store, run)
    assert [stage.name for stage in stages] == ["train", "eval", "routing"]
    train, evaluation, routing = stages
    assert train.output == store.checkpoint(run) / "config.json" and train.partial == (directory / "train",)
    assert evaluation.output == directory / "eval_info.json"
    assert evaluation.produced == directory / "eval" / "eval_info.json"
    assert routing.output == directory / "routing" / "table3.json"
    # A routing table without rows or an eval_info.json without per-episode rewards is not a result.
    routing.output.parent.mkdir(parents=True)
    routing.output.write_text("[]")
    evaluation.output.write_text("{}")
    assert not routing.is_complete() and not evaluation.is_complete()
    record = dataset_stage(plan, store, "transfer_cube")
    assert (
        record.name == "record"
        and record.output == store.dataset_root("transfer_cube") / "scripted_summary.json"
    )
    assert record.partial == ()  # the recorder's --overwrite replaces a broken dataset itself


def test_subprocess_runner_logs_and_exit_code(tmp_path):
    out, err = tmp_path / "o.log", tmp_path / "e.log"
    code = "import sys; print('hello'); print('oops', file=sys.stderr); sys.exit(3)"
    assert subprocess_runner([sys.executable, "-c", code], out, err, None) == 3
    assert out.read_text() == "hello\n" and err.read_text() == "oops\n"


def test_subprocess_runner_kills_a_command_past_its_timeout(tmp_path):
    err = tmp_path / "e.log"
    code = subprocess_runner(
        [sys.executable, "-c", "import time; time.sleep(60)"], tmp_path / "o.log", err, 0.5
    )
    assert code == TIMEOUT_EXIT_CODE and "killed after 0.5 s" in err.read_text()
