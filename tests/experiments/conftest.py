"""Fixtures of the harness tests: a tiny plan, and fake CLIs that write what the real ones would."""

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from helpers import TINY_DIMS
from lerobot_meat.experiments import LocalExecutor


def eval_info(max_rewards: list[float]) -> dict:
    """The part of lerobot-eval's eval_info.json the harness reads."""
    return {"per_task": [{"task_group": "aloha", "metrics": {"max_rewards": max_rewards}}], "overall": {}}


class FakeCLIs:
    """A command runner that writes what each real CLI would, from its argv.

    `fail` maps a substring of the command line to the stderr of a failure (exit code 1).
    """

    def __init__(self, fail: dict[str, str] | None = None, rewards: list[float] | None = None):
        self.fail = fail or {}
        self.rewards = rewards or [4.0, 2.0, 0.0]
        self.calls: list[list[str]] = []

    def names(self) -> list[str]:
        return [Path(cmd[0]).name for cmd in self.calls]

    def __call__(self, cmd, stdout: Path, stderr: Path, timeout) -> int:
        self.calls.append(list(cmd))
        stdout.write_text("")
        line = " ".join(cmd)
        for needle, message in self.fail.items():
            if needle in line:
                stderr.write_text(message)
                return 1
        stderr.write_text("")
        args = dict(arg.lstrip("-").split("=", 1) for arg in cmd[1:] if "=" in arg)
        name = Path(cmd[0]).name
        if cmd[1:3] == ["-m", "lerobot_meat.datasets.convert"]:  # lerobot-meat-convert
            (Path(args["dataset.root"]) / "meta").mkdir(parents=True, exist_ok=True)
            (Path(args["dataset.root"]) / "meta" / "info.json").write_text(json.dumps({"total_episodes": 2}))
        if name == "lerobot-meat-scripted":
            root = Path(args["dataset.root"])
            root.mkdir(parents=True, exist_ok=True)  # --overwrite=true
            summary = {
                "task": args.get("task") or args["tasks"],  # --tasks: a task group
                "n_episodes": 2,
                "n_success": 2,
                "n_saved": 2,
                "success_rate": 1.0,
            }
            (root / "scripted_summary.json").write_text(json.dumps(summary))
        elif name == "lerobot-train":
            Path(args["output_dir"]).mkdir(parents=True)  # like lerobot-train, refuses an existing dir
            checkpoint = Path(args["output_dir"]) / "checkpoints" / "last" / "pretrained_model"
            checkpoint.mkdir(parents=True)
            (checkpoint / "config.json").write_text("{}")
        elif name == "lerobot-eval":
            Path(args["output_dir"]).mkdir(parents=True)
            (Path(args["output_dir"]) / "eval_info.json").write_text(json.dumps(eval_info(self.rewards)))
        elif name == "lerobot-meat-chunk-error":  # measure: per-position errors that grow along the chunk
            from lerobot_meat.evaluation.chunk_error import ChunkErrors

            seed = int(Path(args["policy.path"]).parts[-5].removeprefix("seed_"))
            counts = [[4.0, 3.0, 2.0], [4.0, 4.0, 4.0]]
            sums = [[(1 + k) * (1 + 0.1 * seed) * c for k, c in enumerate(row)] for row in counts]
            output = Path(args["output_dir"]) / "chunk_error.json"  # measure's fixed file in the run dir
            ChunkErrors("ckpt", "act", 3, [0, 1], sums, counts).save(output)
        elif name == "lerobot-meat-routing":
            Path(args["output_dir"]).mkdir(parents=True)
            row = {
                "variant": "MEAT",
                "normalized_entropy": 0.9,
                "effective_experts": 3.5,
                "kl_to_uniform": 0.1,
            }
            (Path(args["output_dir"]) / "table3.json").write_text(json.dumps([row]))
        return 0


@pytest.fixture
def plan_dict() -> dict:
    """A fresh two-model plan on state + object pose, small enough for the real CLIs on CPU."""
    return {
        "name": "tiny",
        "tasks": ["transfer_cube"],
        "seeds": [0],
        "observation": {"cameras": [], "environment_state": True},
        "dataset": {"num_episodes": 2, "episode_length": 60, "shadows": False},
        "train": {"steps": 2, "batch_size": 2, "log_freq": 1},
        "eval": {"n_episodes": 1, "batch_size": 1, "seed": 1000, "episode_length": 10},
        "routing": {"episodes": 1, "max_steps": 20},
        "policy_flags": dict(TINY_DIMS),
        "models": {"act": {"type": "act"}, "meat": {"type": "meat"}},
    }


@pytest.fixture
def quiet() -> Callable[[FakeCLIs], LocalExecutor]:
    """A local executor around a fake runner, with no progress bar and no log lines."""
    return lambda runner: LocalExecutor(runner, progress=False, log=lambda _: None)


@pytest.fixture
def fake_clis() -> type[FakeCLIs]:
    return FakeCLIs


@pytest.fixture
def write_run() -> Callable[..., Path]:
    """Write one run's directory by hand: a done run with eval results, or a failed one with its error."""

    def write(
        out: Path, task: str, model: str, seed: int, rewards: list[float] | None, error: str = ""
    ) -> Path:
        directory = out / "runs" / task / model / f"seed_{seed}"
        directory.mkdir(parents=True)
        status = {"run": f"{task}/{model}/seed_{seed}", "status": "failed" if rewards is None else "done"}
        if rewards is None:
            status.update(failed_stage="train", error=error)
        else:
            (directory / "eval_info.json").write_text(json.dumps(eval_info(rewards)))
        (directory / "status.json").write_text(json.dumps(status))
        return directory

    return write
