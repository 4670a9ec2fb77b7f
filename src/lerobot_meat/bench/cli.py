"""`lerobot-meat-bench` / `python -m lerobot_meat.bench`: flags -> settings -> run -> Markdown and JSON.

lerobot-meat-bench --quick=true                     # a smoke run: tiny dims, numbers meaningless
lerobot-meat-bench --threads=1 --models='[meat,act,dense_act]' --layer=false --output_dir=outputs/bench
lerobot-meat-bench --device=cuda --policies=false --layer_batches='[1,8,32]' --profile=true
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_meat.bench.models import DiffusionUnavailableError, check_models_importable
from lerobot_meat.bench.records import BenchmarkRun, TargetVerdict
from lerobot_meat.bench.report import PerformanceTargets, evaluate_targets, markdown_report
from lerobot_meat.bench.run import run_benchmark
from lerobot_meat.bench.settings import QUICK_IMAGE_SIZE, BenchmarkSettings, quick_settings
from lerobot_meat.command_line import Command, CommandError

# The project's performance targets, as docs/benchmarks.md states them.
DEFAULT_TARGETS = PerformanceTargets(layer_max=1.10, policy_max=1.10, diffusion_min=16.0)
# What --output_dir holds: the run as JSON and the printed tables as Markdown.
JSON_FILE = "benchmark.json"
MARKDOWN_FILE = "benchmark.md"
DEFAULT_IMAGE_SIZE = BenchmarkSettings.__dataclass_fields__["image_size"].default

# Fields whose value, when given, overrides the settings field of the same name (None leaves the default,
# which --quick=true makes tiny).
_OVERRIDES = ("batch_size", "repetitions", "warmup", "act_select_steps", "layer_repetitions", "optimizer",
              "threads", "seed")  # fmt: skip
_TUPLE_OVERRIDES = ("layer_batches", "cameras", "models")


@dataclass
class BenchConfig:
    device: str = "cpu"  # cpu, cuda or cuda:N
    image_height: int | None = None  # of every camera image (default 480; --quick=true: 32)
    image_width: int | None = None  # of every camera image (default 640; --quick=true: 32)
    cameras: list[str] | None = None  # camera names (default: [top])
    batch_size: int | None = None  # training-step batch (default 2)
    repetitions: int | None = None  # timed repetitions per figure (default 5)
    warmup: int | None = None  # untimed calls before timing (default 1)
    # select_action calls per repetition for the ACT family (default 4; Diffusion: one queue cycle)
    act_select_steps: int | None = None
    layer_batches: list[int] | None = None  # batches of the layer micro-benchmark (default: [1, batch_size])
    layer_repetitions: int | None = None  # layer micro-benchmark repetitions (default 20)
    optimizer: str | None = None  # fused, foreach or for-loop (default fused)
    threads: int | None = None  # torch.set_num_threads (default: PyTorch's)
    # which models (default: all; diffusion needs LeRobot's diffusion extra from LeRobot 0.6 on,
    # pip install "lerobot[diffusion]")
    models: list[str] | None = None
    seed: int | None = None  # seeds the weights and the inputs (default 0)
    policies: bool = True  # time the policies (false: only the MoE layer micro-benchmark)
    layer: bool = True  # time the MoE layer against the dense FFN of equal active FLOPs
    quick: bool = False  # tiny dims and few repetitions (a smoke test)
    profile: bool = False  # add torch.profiler op tables (MEAT, dense ACT, both layers)
    output_dir: Path | None = None  # also write benchmark.json and benchmark.md here
    progress: bool = True  # a progress bar
    # on CUDA, the TF32 matmuls and cudnn.benchmark that lerobot-train / lerobot-eval set (false: PyTorch's
    # defaults, fp32 matmuls, no cuDNN autotuning)
    lerobot_cuda_flags: bool = True
    layer_target: float = DEFAULT_TARGETS.layer_max  # MoE layer / dense layer, at most
    policy_target: float = DEFAULT_TARGETS.policy_max  # MEAT / FLOP-matched dense ACT (chunk, step), at most
    diffusion_target: float = DEFAULT_TARGETS.diffusion_min  # Diffusion Policy / MEAT chunk latency, at least

    def __post_init__(self) -> None:
        if not (self.policies or self.layer):
            raise ValueError("--policies=false and --layer=false leave nothing to benchmark")
        self.settings()  # the settings refuse a bad value naming its flag, before any timing

    def settings(self) -> BenchmarkSettings:
        """The settings: --quick=true starts from `quick_settings`, the flags given override."""
        overrides: dict[str, Any] = {
            "device": self.device,
            "run_policies": self.policies,
            "run_layer": self.layer,
            "progress": self.progress,
            "profile": self.profile,
            "lerobot_cuda_flags": self.lerobot_cuda_flags,
        }
        overrides |= {name: getattr(self, name) for name in _OVERRIDES if getattr(self, name) is not None}
        overrides |= {name: tuple(getattr(self, name)) for name in _TUPLE_OVERRIDES
                      if getattr(self, name) is not None}  # fmt: skip
        height, width = QUICK_IMAGE_SIZE if self.quick else DEFAULT_IMAGE_SIZE
        overrides["image_size"] = (self.image_height or height, self.image_width or width)
        return quick_settings(**overrides) if self.quick else BenchmarkSettings(**overrides)

    def targets(self) -> PerformanceTargets:
        return PerformanceTargets(self.layer_target, self.policy_target, self.diffusion_target)


def write_outputs(run: BenchmarkRun, verdicts: list[TargetVerdict], report: str, output_dir: Path) -> None:
    """The JSON and the Markdown into `output_dir`."""
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / JSON_FILE).write_text(json.dumps(run.to_dict(verdicts), indent=2, default=str) + "\n")
    (output_dir / MARKDOWN_FILE).write_text(report + "\n")


def benchmark(config: BenchConfig) -> None:
    """Run, print the Markdown tables, write the JSON and Markdown files when asked to."""
    settings = config.settings()
    try:
        check_models_importable(settings)
    except DiffusionUnavailableError as error:
        raise CommandError(str(error)) from error
    if config.output_dir is not None and Path(config.output_dir).is_file():
        raise CommandError(f"--output_dir={config.output_dir} is a file, not a directory")
    run = run_benchmark(settings)
    verdicts = evaluate_targets(run, config.targets())
    report = markdown_report(run, verdicts)
    print(report)
    if config.output_dir is not None:
        write_outputs(run, verdicts, report, Path(config.output_dir))


COMMAND = Command(
    prog="lerobot-meat-bench",
    config_class=BenchConfig,
    run=benchmark,
    description="Benchmark MEAT against ACT, a FLOP-matched dense ACT and Diffusion Policy, and the MoE "
    "layer against the dense FFN of equal active FLOPs.",
    exit_status="exit status: 0 when the tables are printed (and written), 2 for a bad flag or a model whose "
    "extra is missing (one line, before any timing), 130 on Ctrl-C (nothing written).",
    interrupted="interrupted; nothing was written",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
