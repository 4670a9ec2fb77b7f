"""Eager against `torch.compile` (inductor) for MEAT, ACT and the FLOP-matched dense ACT, on this machine.

Per model, two copies with the same weights: one eager, one whose `predict_action_chunk` (what LeRobot 0.7's
`--use_torch_compile` compiles, and what `select_action` calls) and training `forward` are compiled. Timed,
interleaved eager / compiled in every repetition, after untimed warm-up calls (the compiles happen there):

- `predict_action_chunk` at batch 1 (a whole chunk: what plain chunking pays once per `chunk_size` steps);
- `select_action` with temporal ensembling (a query every step, as the paper deploys), per step;
- a training step at `--batch_size`: forward + backward + fused AdamW step + `zero_grad`.

The transformer has the paper's dims (bench defaults); the camera size is a flag, since training at 480x640
with batch 8 is slow on a CPU. Medians over the repetitions, ratios compiled / eager and MEAT / dense ACT.
On CUDA every timing synchronizes the device and the run sets the backend flags lerobot-train sets (TF32
matmuls, cudnn.benchmark); `--compile_mode=reduce-overhead` is torch.compile's CUDA-graph mode (the JSON
counts the graphs inductor skipped), and `--mixed_precision=bf16` runs every forward (eager and compiled)
under bf16 autocast, as LeRobot 0.7's `--accelerator.mixed_precision=bf16` trains.

    python benchmarks/compiled_vs_eager.py --threads=1 --repetitions=5 --output_dir=/tmp/compiled_vs_eager
    python benchmarks/compiled_vs_eager.py --models='[meat]' --meat_dispatch=sorted  # compiled MEAT, sorted
    python benchmarks/compiled_vs_eager.py --device=cuda --compile_mode=reduce-overhead --mixed_precision=bf16
    python benchmarks/compiled_vs_eager.py --quick=true   # tiny dims: checks the script, numbers meaningless
"""

import contextlib
import copy
import json
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from torch._dynamo.utils import counters as dynamo_counters

from lerobot_meat.bench.measure import time_call
from lerobot_meat.bench.models import build_policy, make_inputs, make_optimizer
from lerobot_meat.bench.run import lerobot_cuda_backends
from lerobot_meat.bench.settings import BenchmarkSettings, quick_settings
from lerobot_meat.command_line import Command
from lerobot_meat.moe import DISPATCHES

MODELS = ("meat", "act", "dense_act")
FIGURES = ("chunk_ms", "select_action_ms", "train_step_ms")
OUTPUT_FILE = "compiled_vs_eager.json"
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
MIXED_PRECISION = {"no": None, "bf16": torch.bfloat16}  # LeRobot 0.7's --accelerator.mixed_precision values


@dataclass
class CompiledVsEagerConfig:
    models: list[str] = field(default_factory=lambda: list(MODELS))  # of meat, act, dense_act
    repetitions: int = 5  # timed repetitions per figure
    select_steps: int = 4  # select_action steps per repetition
    batch_size: int = 8  # training step batch
    image_height: int = 96  # of the camera image (ignored with --quick=true)
    image_width: int = 128  # of the camera image (ignored with --quick=true)
    threads: int | None = None  # torch.set_num_threads (default: PyTorch's)
    meat_dispatch: str = "auto"  # the compiled MEAT's dispatch: auto, or one of moe.DISPATCHES
    device: str = "cpu"  # cpu, cuda or cuda:N
    compile_mode: str = "default"  # torch.compile's mode; reduce-overhead: CUDA graphs
    mixed_precision: str = "no"  # no, or bf16: every forward under bf16 autocast
    quick: bool = False  # tiny dims: checks the script only
    output_dir: Path | None = None  # also write the medians and samples here, as compiled_vs_eager.json

    def __post_init__(self) -> None:
        if not self.models or set(self.models) - set(MODELS):
            raise ValueError(f"--models must be a non-empty subset of {list(MODELS)}, got {self.models}")
        dispatches = ["auto", *DISPATCHES]
        if self.meat_dispatch not in dispatches:
            raise ValueError(f"--meat_dispatch must be one of {dispatches}, got {self.meat_dispatch!r}")
        if self.repetitions < 1 or self.select_steps < 1 or self.batch_size < 1:
            raise ValueError("--repetitions, --select_steps and --batch_size must be >= 1")
        if self.compile_mode not in COMPILE_MODES:
            modes = list(COMPILE_MODES)
            raise ValueError(f"--compile_mode must be one of {modes}, got {self.compile_mode!r}")
        if self.mixed_precision not in MIXED_PRECISION:
            choices = list(MIXED_PRECISION)
            raise ValueError(f"--mixed_precision must be one of {choices}, got {self.mixed_precision!r}")


class Variant:
    """One policy copy (eager or compiled) with its inputs and optimizer."""

    def __init__(
        self, policy, inputs, settings: BenchmarkSettings, compile_mode: str | None, mixed_precision: str
    ):
        self.policy, self.inputs = policy, inputs
        self.device = torch.device(settings.device)
        if compile_mode is not None:
            # Instance attributes shadow the methods: `select_action` then calls the compiled chunk.
            policy.predict_action_chunk = torch.compile(policy.predict_action_chunk, mode=compile_mode)
            policy.forward = torch.compile(policy.forward, mode=compile_mode)
        self.optimizer = make_optimizer(policy, settings.optimizer)
        self.dtype = MIXED_PRECISION[mixed_precision]

    def _autocast(self):
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.dtype)

    def timed_ms(self, fn) -> float:
        """Milliseconds of `fn()`, the device synchronized before and after."""
        return time_call(fn, self.device) * 1e3

    def _inference(self, fn) -> None:
        with torch.no_grad(), self._autocast():
            fn()

    def chunk(self) -> float:
        self.policy.eval()
        observation = self.inputs.observation
        return self.timed_ms(lambda: self._inference(lambda: self.policy.predict_action_chunk(observation)))

    def select_action(self, steps: int) -> list[float]:
        self.policy.eval()
        self.policy.reset()
        observation = self.inputs.observation
        return [
            self.timed_ms(lambda: self._inference(lambda: self.policy.select_action(dict(observation))))
            for _ in range(steps)
        ]

    def train_step(self) -> float:
        self.policy.train()

        def step() -> None:
            with self._autocast():  # the forward only, as accelerate autocasts
                loss, _ = self.policy.forward(self.inputs.act_batch)
            loss.backward()
            self.optimizer.step()
            self.optimizer.zero_grad(set_to_none=True)

        return self.timed_ms(step)


def measure(model: str, settings: BenchmarkSettings, config: "CompiledVsEagerConfig") -> dict:
    repetitions, select_steps, meat_dispatch = config.repetitions, config.select_steps, config.meat_dispatch
    eager_policy = build_policy(model, settings)
    compiled_policy = copy.deepcopy(eager_policy)
    if model == "meat":  # the compiled copy's dispatch ("auto": "dense" when traced; see lerobot_meat.moe)
        for moe in compiled_policy.moe_modules():
            moe.dispatch = meat_dispatch
    inputs = make_inputs(settings, n_obs_steps=1, horizon=settings.chunk_size)
    variants = {
        "eager": Variant(eager_policy, inputs, settings, None, config.mixed_precision),
        "compiled": Variant(compiled_policy, inputs, settings, config.compile_mode, config.mixed_precision),
    }
    warm_up_s = {}
    for name, variant in variants.items():  # untimed: the compiles, the allocator, the optimizer state
        start = time.perf_counter()
        variant.chunk()
        variant.select_action(2)
        variant.train_step()
        variant.train_step()
        warm_up_s[name] = time.perf_counter() - start
    samples = {name: {figure: [] for figure in FIGURES} for name in variants}
    graphs_before = dynamo_counters["stats"]["unique_graphs"]
    for repetition in range(repetitions):
        order = list(variants) if repetition % 2 == 0 else list(variants)[::-1]
        for name in order:
            variant = variants[name]
            samples[name]["chunk_ms"].append(variant.chunk())
            samples[name]["select_action_ms"].append(statistics.median(variant.select_action(select_steps)))
            samples[name]["train_step_ms"].append(variant.train_step())
    medians = {
        name: {f: statistics.median(v) for f, v in figures.items()} for name, figures in samples.items()
    }
    # Graphs dynamo compiled while timing: 0 means no recompiles across calls of the same shapes.
    compiled_while_timing = dynamo_counters["stats"]["unique_graphs"] - graphs_before
    return {
        "warm_up_s": warm_up_s,
        "compiled_while_timing": compiled_while_timing,
        # Graphs inductor ran without CUDA graphs under --compile_mode=reduce-overhead, and why (so far).
        "cudagraph_skips": dict(dynamo_counters["inductor"]).get("cudagraph_skips", 0),
        "median": medians,
        "samples": samples,
    }


def markdown(results: dict[str, dict]) -> str:
    lines = [
        "| model | mode | chunk (ms) | select_action, ensembling (ms/step) | training step (ms) |",
        "|---|---|---|---|---|",
    ]
    for model, result in results.items():
        for mode in ("eager", "compiled"):
            m = result["median"][mode]
            lines.append(
                f"| {model} | {mode} | {m['chunk_ms']:.1f} | {m['select_action_ms']:.1f} | "
                f"{m['train_step_ms']:.1f} |"
            )
    warm_ups = ", ".join(
        f"{model} {r['warm_up_s']['compiled']:.0f} s (eager {r['warm_up_s']['eager']:.0f} s), "
        f"{r['compiled_while_timing']} graphs compiled while timing"
        for model, r in results.items()
    )
    lines += ["", f"Warm-up with the compiles: {warm_ups}."]
    lines += ["", "| ratio | chunk | select_action | training step |", "|---|---|---|---|"]
    for model, result in results.items():
        e, c = result["median"]["eager"], result["median"]["compiled"]
        lines.append(
            f"| {model} compiled / eager | " + " | ".join(f"{c[f] / e[f]:.2f}" for f in FIGURES) + " |"
        )
    if "meat" in results and "dense_act" in results:
        for mode in ("eager", "compiled"):
            meat, dense = results["meat"]["median"][mode], results["dense_act"]["median"][mode]
            ratios = " | ".join(f"{meat[f] / dense[f]:.2f}" for f in FIGURES)
            lines.append(f"| MEAT / dense ACT, {mode} | {ratios} |")
    return "\n".join(lines)


def compare(config: CompiledVsEagerConfig) -> None:
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    base = quick_settings() if config.quick else BenchmarkSettings()
    settings = replace(
        base,
        batch_size=config.batch_size,
        image_size=base.image_size if config.quick else (config.image_height, config.image_width),
        threads=config.threads,
        device=config.device,
    )
    results = {}
    for model in config.models:
        print(f"{model}: building, compiling and timing ...", flush=True)
        with lerobot_cuda_backends(torch.device(settings.device), enabled=True):
            results[model] = measure(model, settings, config)
    table = markdown(results)
    print(table)
    if config.output_dir is not None:
        record = {
            "settings": {
                "image_size": settings.image_size,
                "batch_size": settings.batch_size,
                "chunk_size": settings.chunk_size,
                "transformer_dims": settings.transformer_dims,
                "moe": settings.moe,
                "threads": torch.get_num_threads(),
                "repetitions": config.repetitions,
                "select_steps": config.select_steps,
                "quick": config.quick,
                "meat_dispatch": config.meat_dispatch,
                "device": config.device,
                "compile_mode": config.compile_mode,
                "mixed_precision": config.mixed_precision,
                "lerobot_cuda_flags": settings.device != "cpu",
            },
            "environment": {
                "torch": torch.__version__,
                "python": platform.python_version(),
                "machine": platform.processor() or platform.machine(),
                "gpu": torch.cuda.get_device_name(settings.device) if settings.device != "cpu" else None,
            },
            "results": results,
            "markdown": table,
        }
        Path(config.output_dir).mkdir(parents=True, exist_ok=True)
        (Path(config.output_dir) / OUTPUT_FILE).write_text(json.dumps(record, indent=2))


COMMAND = Command(
    prog="benchmarks/compiled_vs_eager.py",
    config_class=CompiledVsEagerConfig,
    run=compare,
    description=__doc__.split("\n")[0],
    interrupted="interrupted; nothing was written",
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
