"""A run as Markdown tables, and its verdicts against performance targets.

The thresholds are parameters: `cli.py` passes the project's performance targets as docs/benchmarks.md
states them, and can be told others.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from lerobot_meat.bench.records import (
    BenchmarkRun,
    Interval,
    LayerResults,
    PolicyResults,
    ProfileTable,
    TargetVerdict,
    TimingSummary,
)


@dataclass(frozen=True)
class PerformanceTargets:
    """Ratio thresholds a run is judged against.

    Attributes:
        layer_max: MoE layer / dense layer of equal active FLOPs, every layer case, at most.
        policy_max: MEAT / FLOP-matched dense ACT, chunk latency and training step, at most.
        diffusion_min: Diffusion Policy / MEAT chunk latency, at least.
    """

    layer_max: float
    policy_max: float
    diffusion_min: float


def target_verdict(name: str, value: float, ci95: Interval, threshold: float, at_most: bool) -> TargetVerdict:
    """`value <= threshold` (at_most) or `value >= threshold` (not at_most), and whether `ci95` decides it."""

    def meets(x: float) -> bool:
        return x <= threshold if at_most else x >= threshold

    return TargetVerdict(
        target=name,
        value=value,
        ci95=ci95,
        threshold=f"{'<=' if at_most else '>='} {threshold}",
        met=meets(value),
        decided=meets(ci95[0]) == meets(ci95[1]),
    )


def evaluate_targets(run: BenchmarkRun, targets: PerformanceTargets) -> list[TargetVerdict]:
    """The targets against the measured ratios, for the parts and model pairs that were run."""
    verdicts = []
    if run.layer is not None:
        verdicts += [
            target_verdict(
                f"MoE layer / dense layer, {case.mode}, {case.stack} tokens, batch {case.batch}",
                case.ratio,
                case.ratio_ci95,
                targets.layer_max,
                at_most=True,
            )
            for case in run.layer.cases
        ]
    policies = run.policies
    if policies is not None and "meat/dense_act" in policies.ratios:
        ratios, intervals = policies.ratios["meat/dense_act"], policies.ratio_ci95["meat/dense_act"]
        for figure, value, ci95 in (
            ("chunk_latency", ratios.chunk_latency, intervals.chunk_latency),
            ("train_step", ratios.train_step, intervals.train_step),
        ):
            verdicts.append(
                target_verdict(
                    f"MEAT / FLOP-matched dense ACT, {figure}", value, ci95, targets.policy_max, at_most=True
                )
            )
    if policies is not None and "diffusion/meat" in policies.ratios:
        verdicts.append(
            target_verdict(
                "Diffusion / MEAT, chunk_latency",
                policies.ratios["diffusion/meat"].chunk_latency,
                policies.ratio_ci95["diffusion/meat"].chunk_latency,
                targets.diffusion_min,
                at_most=False,
            )
        )
    return verdicts


def _spread(stats: TimingSummary, digits: int = 1) -> str:
    return f"{stats.median:.{digits}f} ({stats.min:.{digits}f}–{stats.max:.{digits}f})"


def _interval(ci95: Interval, digits: int = 3) -> str:
    return f"{ci95[0]:.{digits}f}–{ci95[1]:.{digits}f}"


def _millions(value: float | None) -> str:
    return "–" if value is None else f"{value / 1e6:.1f}"


def _on_off(flag: bool) -> str:
    return "on" if flag else "off"


def _header(run: BenchmarkRun) -> str:
    settings, env = run.settings, run.environment
    if settings.device == "cpu":
        device = f"{env.cpu}, {env.torch_threads} threads"
    else:
        device = env.cuda_details.gpu if env.cuda_details is not None else env.cpu
    height, width = settings.image_size
    line = (
        f"Device: {settings.device} ({device}); torch {env.torch}, lerobot {env.lerobot}; "
        f"{len(settings.cameras)} camera(s) {height}x{width}, state {settings.state_dim}, "
        f"chunk {settings.chunk_size}; {settings.repetitions} repetitions, median (min–max); "
        f"AdamW {settings.optimizer}"
    )
    if env.cuda_details is not None:
        line += (
            f"; TF32 matmuls {_on_off(env.cuda_details.tf32_matmul)}, "
            f"cudnn.benchmark {_on_off(env.cuda_details.cudnn_benchmark)}"
        )
    if settings.quick:
        line += " — QUICK MODE, tiny dims: not real figures"
    return line


def _policy_tables(policies: PolicyResults, batch_size: int) -> list[str]:
    lines = [
        f"| Model | Params total (M) | Active / token (M) | FFN MACs / token (M) | Chunk GFLOPs "
        f"| Chunk latency, batch 1 (ms) | select_action (ms / step) | Control rate (Hz) "
        f"| Train step, batch {batch_size} (ms) | Peak mem. inference (MB) | Peak mem. train (MB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for model in policies.models.values():
        lines.append(
            f"| {model.label} | {_millions(model.params_total)} "
            f"| {_millions(model.params_active_per_token)} | {_millions(model.ffn_macs_per_token)} "
            f"| {model.chunk_gflops:.1f} | {_spread(model.chunk_latency_ms)} "
            f"| {_spread(model.select_action_ms_per_step)} | {model.control_rate_hz:.2f} "
            f"| {_spread(model.train_step_ms, digits=0)} | {model.memory.inference_peak_mb:.0f} "
            f"| {model.memory.train_peak_mb:.0f} |"
        )
    faults = "; ".join(
        f"{model.label} {model.chunk_page_faults:.0f} / {model.train_step_page_faults:.0f}"
        for model in policies.models.values()
    )
    lines += ["", f"Host minor page faults per call (median), chunk / train step: {faults}.", ""]
    if not policies.ratios:
        return lines
    lines += [
        "| Ratio | Chunk latency | select_action / step | Train step | Params total | Active params "
        "| Chunk GFLOPs | Peak train memory |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for pair, r in policies.ratios.items():
        ci = policies.ratio_ci95[pair]
        timed = " | ".join(
            f"{value:.2f} ({_interval(interval, digits=2)})"
            for value, interval in (
                (r.chunk_latency, ci.chunk_latency),
                (r.select_action_per_step, ci.select_action_per_step),
                (r.train_step, ci.train_step),
            )
        )
        lines.append(
            f"| {pair} | {timed} | {r.params_total:.2f} | {r.params_active_per_token:.2f} "
            f"| {r.chunk_gflops:.2f} | {r.train_peak_memory:.2f} |"
        )
    return [*lines, "", "Timed ratios: ratio of medians (paired-bootstrap 95% CI).", ""]


def _layer_table(layer: LayerResults, repetitions: int) -> list[str]:
    dims, macs = layer.dims, layer.macs_per_token
    lines = [
        f"MoE layer: d={dims.dim_model}, {dims.n_experts} experts of ff {dims.dim_feedforward}, "
        f"top-{dims.top_k}, {dims.n_shared_experts} shared; dense ff {dims.dense_feedforward}. "
        f"Counted MACs/token: MoE {macs.moe / 1e6:.3f}M (+ router {macs.moe_router / 1e3:.1f}k), "
        f"dense {macs.dense / 1e6:.3f}M. {repetitions} repetitions, median (min–max).",
        "",
        "| Batch | Stack | Tokens | Mode | MoE (ms) | Dense (ms) | MoE / dense | 95% CI "
        "| Host page faults / call, MoE / dense |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case in layer.cases:
        lines.append(
            f"| {case.batch} | {case.stack} | {case.tokens} | {case.mode} "
            f"| {_spread(case.moe_ms, digits=2)} | {_spread(case.dense_ms, digits=2)} "
            f"| {case.ratio:.3f} | {_interval(case.ratio_ci95)} "
            f"| {case.moe_page_faults:.0f} / {case.dense_page_faults:.0f} |"
        )
    return [*lines, ""]


def _profiles(run: BenchmarkRun) -> dict[str, ProfileTable]:
    tables: dict[str, ProfileTable] = {}
    if run.policies is not None and run.policies.profile is not None:
        for name, profile in run.policies.profile.items():
            tables |= {f"{name} chunk": profile.chunk, f"{name} train_step": profile.train_step}
    if run.layer is not None and run.layer.profile is not None:
        for field in dataclasses.fields(run.layer.profile):
            tables[f"layer {field.name}"] = getattr(run.layer.profile, field.name)
    return tables


def _profile_table(profiles: dict[str, ProfileTable]) -> list[str]:
    lines = ["| Profile (self time per call) | Total (ms) | Top ops: ms (calls) |", "|---|---|---|"]
    for label, table in profiles.items():
        ops = "; ".join(
            f"{op.op.removeprefix('aten::')} {op.self_ms:.1f} ({op.calls:g})" for op in table.ops[:6]
        )
        lines.append(f"| {label} | {table.total_ms:.1f} | {ops} |")
    return [*lines, ""]


def _targets_table(verdicts: list[TargetVerdict]) -> list[str]:
    lines = ["| Target | Measured | 95% CI | Threshold | Met |", "|---|---|---|---|---|"]
    for verdict in verdicts:
        met = "yes" if verdict.met else "NO"
        if not verdict.decided:
            met += " (CI spans the threshold)"
        lines.append(
            f"| {verdict.target} | {verdict.value:.3f} | {_interval(verdict.ci95)} "
            f"| {verdict.threshold} | {met} |"
        )
    return [
        *lines,
        "",
        "95% CI: percentile bootstrap over the repetitions, each repetition's pair of timings kept together.",
        "",
    ]


def markdown_report(run: BenchmarkRun, verdicts: list[TargetVerdict]) -> str:
    """The run as Markdown tables: models, ratios, layer micro-benchmark, profiles, target verdicts."""
    lines = [_header(run), ""]
    if run.policies is not None:
        lines += _policy_tables(run.policies, run.settings.batch_size)
    if run.layer is not None:
        lines += _layer_table(run.layer, run.settings.layer_repetitions)
    profiles = _profiles(run)
    if profiles:
        lines += _profile_table(profiles)
    if verdicts:
        lines += _targets_table(verdicts)
    return "\n".join(lines)
