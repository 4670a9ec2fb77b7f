"""Speed and cost benchmark: MEAT against ACT, a FLOP-matched dense ACT and LeRobot's Diffusion Policy,
and the MoE layer against the dense FFN of equal active FLOPs.

Everything runs in one process on the same inputs, interleaved: every repetition visits every model (in a
rotating order) before the next starts. Each figure is the median over the repetitions with its spread,
and every timed ratio has a paired-bootstrap 95% interval. docs/benchmarks.md has the runs and what they
mean; `python -m lerobot_meat.bench --help` (or `lerobot-meat-bench`) the options.

Models (all with the same cameras, state and action sizes):
    meat       MEATConfig defaults = the paper's Table 11 (dim 512, ff 3200, 4 enc / 7 dec layers,
               4 experts, top-2, one shared expert, MoE in every transformer stack).
    act        ACT with the paper's dims (n_decoder_layers=7, dim_feedforward=3200).
    dense_act  ACT whose FFNs are dim_feedforward = 3200 * (top_k + n_shared_experts) wide: the same FFN
               multiply-accumulates per token as MEAT's active experts (counted, `flops.count_ffn_macs`).
    diffusion  LeRobot's DiffusionPolicy with its defaults (100 DDPM steps, U-Net down_dims 512/1024/2048);
               imported only when benchmarked (LeRobot 0.6+: `pip install "lerobot[diffusion]"`).

Modules:
    settings   BenchmarkSettings, quick_settings, the paper's and the --quick=true dims.
    records    the typed results (TimingSummary, MemoryFigures, ModelResult, PairRatios, PairIntervals,
               LayerCase, LayerResults, Environment, TargetVerdict, BenchmarkRun) and their JSON layout.
    measure    timing, host page faults, peak memory, the interleaving order.
    stats      timing summaries, paired-bootstrap ratio intervals.
    profiling  torch.profiler op tables.
    models     building the models, their inputs and their optimizer.
    flops      counted FFN multiply-accumulates per token.
    policies   PolicyBench and benchmark_policies: chunk, select_action, training step, memory.
    layer      benchmark_moe_layer: the MoE layer micro-benchmark.
    run        run_benchmark: the environment record, the CUDA backend flags, the parts asked for.
    report     Markdown tables and verdicts against performance targets given as parameters.
    cli        the command line (`BenchConfig`, `COMMAND`), where the project's target thresholds are set.
"""

from lerobot_meat.bench.records import (
    BenchmarkRun,
    Environment,
    LayerCase,
    LayerResults,
    MemoryFigures,
    ModelResult,
    PairIntervals,
    PairRatios,
    PolicyResults,
    TargetVerdict,
    TimingSummary,
)
from lerobot_meat.bench.run import run_benchmark
from lerobot_meat.bench.settings import BenchmarkSettings, quick_settings

__all__ = [
    "BenchmarkRun",
    "BenchmarkSettings",
    "Environment",
    "LayerCase",
    "LayerResults",
    "MemoryFigures",
    "ModelResult",
    "PairIntervals",
    "PairRatios",
    "PolicyResults",
    "TargetVerdict",
    "TimingSummary",
    "quick_settings",
    "run_benchmark",
]
