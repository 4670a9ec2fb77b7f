"""Wall time of one tiny plan with the local executor and with the Ray executor, through the real CLIs.

The plan is the harness tests' tiny one (Transfer Cube, state + object pose, 2 models x 2 seeds, 2 training
steps, 1 eval episode of 10 steps, routing on 1 episode): each run is mostly the CLIs' start-up. The Ray
executor runs on a local cluster this script starts first (`--num_cpus` CPUs, no dashboard; its start is
timed apart), one CPU per run; each executor records its own dataset.

    HF_HUB_OFFLINE=1 MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_executors.py --num_cpus=2
"""

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from lerobot_meat.command_line import Command

TINY_PLAN = {
    "name": "tiny_executors",
    "tasks": ["transfer_cube"],
    "seeds": [0, 1],
    "observation": {"cameras": [], "environment_state": True},
    "dataset": {"num_episodes": 2, "episode_length": 60, "shadows": False},
    "train": {"steps": 2, "batch_size": 2, "log_freq": 1},
    "eval": {"n_episodes": 1, "batch_size": 1, "seed": 1000, "episode_length": 10},
    "routing": {"episodes": 1, "max_steps": 20},
    "policy_flags": {
        "dim_model": 32,
        "n_heads": 2,
        "dim_feedforward": 64,
        "n_encoder_layers": 1,
        "n_decoder_layers": 1,
        "n_vae_encoder_layers": 1,
        "latent_dim": 8,
        "chunk_size": 10,
        "n_action_steps": 10,
        "pretrained_backbone_weights": None,
    },
    "models": {"act": {"type": "act"}, "meat": {"type": "meat"}},
}


@dataclass
class ExecutorsBenchmarkConfig:
    num_cpus: int = 2  # CPUs of the local Ray cluster

    def __post_init__(self) -> None:
        if self.num_cpus < 1:
            raise ValueError(f"--num_cpus must be at least 1, got {self.num_cpus}")


def run_plan(plan: Path, out: Path, *extra: str) -> float:
    out.mkdir(parents=True)
    argv = [sys.executable, "-m", "lerobot_meat.experiments", "run", f"--plan={plan}", f"--output_dir={out}"]
    start = time.monotonic()
    result = subprocess.run([*argv, "--progress=false", *extra], capture_output=True, text=True, check=False)
    seconds = time.monotonic() - start
    if result.returncode != 0:
        sys.exit(f"{' '.join(argv)} failed:\n{result.stderr[-3000:]}")
    done = sum(json.loads(p.read_text())["status"] == "done" for p in out.glob("runs/*/*/*/status.json"))
    if done != 4:
        sys.exit(f"only {done} of 4 runs done in {out}")
    return seconds


def benchmark(config: ExecutorsBenchmarkConfig) -> None:
    import ray

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.json"
        plan.write_text(json.dumps(TINY_PLAN))
        start = time.monotonic()
        context = ray.init(address="local", num_cpus=config.num_cpus, include_dashboard=False)
        rows.append(("Ray cluster start (ray.init, local)", time.monotonic() - start))
        try:
            address = context.address_info["address"]
            rows.append(("ray executor", run_plan(plan, Path(tmp) / "ray", "--executor.type=ray",
                                                  f"--executor.ray_address={address}")))  # fmt: skip
        finally:
            ray.shutdown()
        rows.append(("local executor", run_plan(plan, Path(tmp) / "local")))
    print("| what | wall s |\n|---|---|")
    for label, seconds in rows:
        print(f"| {label} | {seconds:.1f} |")


COMMAND = Command(
    prog="benchmarks/experiment_executors.py",
    config_class=ExecutorsBenchmarkConfig,
    run=benchmark,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
