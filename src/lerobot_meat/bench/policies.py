"""The policy benchmark: every model's chunk latency, deployed `select_action`, training step and memory.

Measurements are interleaved: every repetition visits every model (in a rotating order) before the next
repetition starts, so a slow drift of the machine (another process, thermal throttling) hits all models
alike instead of biasing whichever model ran last.
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import dataclass, field

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from torch import Tensor
from torch.utils.flop_counter import FlopCounterMode
from tqdm.auto import tqdm

from lerobot_meat.bench.flops import policy_ffn_macs
from lerobot_meat.bench.measure import (
    PeakMemory,
    mb,
    rotated,
    tensor_bytes,
    time_and_count_faults,
    time_call,
)
from lerobot_meat.bench.models import (
    BenchmarkInputs,
    build_policy,
    check_models_importable,
    config_summary,
    make_inputs,
    make_optimizer,
)
from lerobot_meat.bench.profiling import profile_ops
from lerobot_meat.bench.records import (
    MemoryFigures,
    ModelResult,
    PairIntervals,
    PairRatios,
    PolicyProfile,
    PolicyResults,
    SequenceLengths,
)
from lerobot_meat.bench.settings import MODEL_LABELS, BenchmarkSettings
from lerobot_meat.bench.stats import median_count, ratio_interval, summarize
from lerobot_meat.model_card import parameter_counts
from lerobot_meat.modeling_meat import MEATPolicy

# Pair name -> (numerator model, denominator model).
RATIO_PAIRS = {
    "meat/act": ("meat", "act"),
    "meat/dense_act": ("meat", "dense_act"),
    "diffusion/meat": ("diffusion", "meat"),
}


@dataclass
class _Samples:
    """Raw measurements of one model, one entry per timed repetition, in run order."""

    chunk_s: list[float] = field(default_factory=list)
    select_mean_s: list[float] = field(default_factory=list)
    select_max_s: list[float] = field(default_factory=list)
    train_s: list[float] = field(default_factory=list)
    chunk_faults: list[int] = field(default_factory=list)
    train_faults: list[int] = field(default_factory=list)


class PolicyBench:
    """One model under test: its callables for each figure, and the raw measurements."""

    def __init__(
        self, name: str, policy: PreTrainedPolicy, inputs: BenchmarkInputs, settings: BenchmarkSettings
    ):
        self.name = name
        self.policy = policy
        self.settings = settings
        self.device = torch.device(settings.device)
        self.is_diffusion = name == "diffusion"
        self.observation = inputs.observation
        self.diffusion_observation = inputs.diffusion_observation
        self.train_batch = inputs.diffusion_batch if self.is_diffusion else inputs.act_batch
        self.optimizer = make_optimizer(policy, settings.optimizer)
        self.samples = _Samples()
        self.chunk_flops = 0
        self.chunk_length = 0
        self.memory: MemoryFigures | None = None

    # Each figure is a (prepare, call) pair: `prepare` runs untimed right before the timed `call`.

    def prepare_chunk(self) -> None:
        self.policy.eval()
        if self.is_diffusion:
            # Diffusion predicts from its observation queue (n_obs_steps frames); fill it as select_action
            # would, so that the timed call is exactly `predict_action_chunk`.
            self.policy.reset()
            populate_queues(self.policy._queues, self.diffusion_observation)

    def chunk(self) -> Tensor:
        if self.is_diffusion:
            return self.policy.predict_action_chunk(self.diffusion_observation)
        return self.policy.predict_action_chunk(self.observation)

    def select_action_episode(self, steps: int) -> list[float]:
        """Seconds per `select_action` call over `steps` consecutive control steps of a fresh episode."""
        self.policy.eval()
        self.policy.reset()
        # select_action may modify the dict it gets (Diffusion pops "action"); give it a shallow copy.
        return [
            time_call(lambda: self.policy.select_action(dict(self.observation)), self.device)
            for _ in range(steps)
        ]

    def train_step(self) -> None:
        self.policy.train()
        loss, _ = self.policy.forward(self.train_batch)
        loss.backward()
        self.optimizer.step()
        # set_to_none frees the gradients, so each step allocates them anew (as lerobot-train does).
        self.optimizer.zero_grad(set_to_none=True)

    def drop_routing_records(self) -> None:
        """Free what MEAT's MoE layers keep of their last forward (`last_routing`, for routing statistics).

        A training forward (`MEATPolicy.forward`) drops these records first; inference replaces them layer by
        layer. Dropping them before a memory measurement keeps them (layer inputs included, which grow with
        the batch) out of its baseline.
        """
        if isinstance(self.policy, MEATPolicy):
            for moe in self.policy.moe_modules():
                moe.last_routing = None

    def warm_up(self, n_plain: int, select_steps: int) -> None:
        """Untimed calls: `n_plain` chunk calls, then one that counts FLOPs and measures peak memory; at least
        one training step, then one that measures peak memory; then `n_plain` `select_action` episodes of
        `select_steps` steps, so that the first timed episode's slowest step is not a first-call cost.
        """
        for _ in range(n_plain):
            self.prepare_chunk()
            self.chunk()
        self.prepare_chunk()
        self.drop_routing_records()
        with PeakMemory(self.device) as inference_memory, FlopCounterMode(display=False) as flops:
            actions = self.chunk()
        self.chunk_flops = flops.get_total_flops()
        self.chunk_length = actions.shape[1]
        # At least one step first: AdamW creates its state on the first step, which is not a per-step cost.
        for _ in range(max(n_plain, 1)):
            self.train_step()
        self.drop_routing_records()
        with PeakMemory(self.device) as train_memory:
            self.train_step()
        self.policy.eval()
        weights = tensor_bytes(self.policy.parameters()) + tensor_bytes(self.policy.buffers())
        optimizer_state = tensor_bytes(
            value
            for state in self.optimizer.state.values()
            for value in state.values()
            if torch.is_tensor(value)
        )
        self.memory = MemoryFigures(
            source=inference_memory.source,
            weights_mb=mb(weights),
            optimizer_state_mb=mb(optimizer_state),
            inference_transient_mb=mb(inference_memory.peak_bytes),
            inference_peak_mb=mb(weights + inference_memory.peak_bytes),
            train_transient_mb=mb(train_memory.peak_bytes),
            train_peak_mb=mb(weights + optimizer_state + train_memory.peak_bytes),
        )
        for _ in range(n_plain):
            self.select_action_episode(select_steps)

    def time_chunk(self) -> None:
        self.prepare_chunk()
        seconds, page_faults = time_and_count_faults(self.chunk, self.device)
        self.samples.chunk_s.append(seconds)
        self.samples.chunk_faults.append(page_faults)

    def time_select_action(self, steps: int) -> None:
        seconds = self.select_action_episode(steps)
        self.samples.select_mean_s.append(statistics.fmean(seconds))
        self.samples.select_max_s.append(max(seconds))

    def time_train_step(self) -> None:
        seconds, page_faults = time_and_count_faults(self.train_step, self.device)
        self.samples.train_s.append(seconds)
        self.samples.train_faults.append(page_faults)

    def result(self) -> ModelResult:
        if self.memory is None:
            raise RuntimeError(f"{self.name}: warm_up() measures the memory figures; call it first")
        if isinstance(self.policy, MEATPolicy):
            counts = parameter_counts(self.policy)
        else:  # dense: every parameter touches every token
            total = sum(p.numel() for p in self.policy.parameters())
            counts = {"total": total, "active_per_token": total}
        macs = policy_ffn_macs(self.policy)
        select_mean = summarize(self.samples.select_mean_s)
        return ModelResult(
            label=MODEL_LABELS[self.name],
            policy_class=type(self.policy).__name__,
            config=config_summary(self.name, self.policy),
            params_total=counts["total"],
            params_active_per_token=counts["active_per_token"],
            ffn_macs_per_token_per_layer=macs.per_layer,
            ffn_macs_per_token=macs.total,
            router_macs_per_token=macs.router,
            chunk_gflops=self.chunk_flops / 1e9,
            chunk_length=self.chunk_length,
            chunk_latency_ms=summarize(self.samples.chunk_s),
            select_action_ms_per_step=select_mean,
            select_action_max_step_ms=summarize(self.samples.select_max_s),
            control_rate_hz=1e3 / select_mean.median,
            train_step_ms=summarize(self.samples.train_s),
            chunk_page_faults=median_count(self.samples.chunk_faults),
            train_step_page_faults=median_count(self.samples.train_faults),
            memory=self.memory,
        )


def _select_steps(name: str, policy: PreTrainedPolicy, settings: BenchmarkSettings) -> int:
    if name == "diffusion":
        return policy.config.n_action_steps * settings.diffusion_select_cycles
    return settings.act_select_steps


def _sequence_lengths(policies: dict[str, PreTrainedPolicy]) -> SequenceLengths:
    lengths: dict[str, int | None] = {"encoder": None, "decoder": None}
    if "meat" in policies:
        for moe in policies["meat"].moe_modules():  # its last forward recorded each stack's length
            if moe.last_routing is not None and moe.stack in lengths:
                lengths[moe.stack] = moe.last_routing.sequence_shape[0]
    return SequenceLengths(**lengths)


def benchmark_policies(settings: BenchmarkSettings) -> PolicyResults:
    """Build every requested model, warm up, then time the interleaved repetitions."""
    check_models_importable(settings)
    device = torch.device(settings.device)
    policies = {name: build_policy(name, settings) for name in settings.models}
    diffusion = policies.get("diffusion")
    inputs = (
        make_inputs(settings, diffusion.config.n_obs_steps, diffusion.config.horizon)
        if diffusion is not None
        else make_inputs(settings, n_obs_steps=1, horizon=0)
    )
    benches = [PolicyBench(name, policy, inputs, settings) for name, policy in policies.items()]
    select_steps = {name: _select_steps(name, policy, settings) for name, policy in policies.items()}

    progress = tqdm(
        total=len(benches) * (1 + settings.repetitions * 3),
        desc="policies",
        disable=not settings.progress,
        file=sys.stderr,
    )
    for bench in benches:
        progress.set_postfix_str(f"warm-up {bench.name}")
        bench.warm_up(settings.warmup, select_steps[bench.name])
        progress.update()
    for rep in range(settings.repetitions):
        # Rotate the order every repetition so no model always runs right after the same other one.
        order = rotated(benches, rep)
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} chunk {bench.name}")
            bench.time_chunk()
            progress.update()
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} select_action {bench.name}")
            bench.time_select_action(select_steps[bench.name])
            progress.update()
        for bench in order:
            progress.set_postfix_str(f"rep {rep + 1} train {bench.name}")
            bench.time_train_step()
            progress.update()
    progress.close()

    # Before the results: counting the FFN MACs runs MEAT's MoE layers on other inputs.
    tokens = _sequence_lengths(policies)
    models = {bench.name: bench.result() for bench in benches}
    profiles = None
    if settings.profile:
        profiles = {
            bench.name: PolicyProfile(
                chunk=profile_ops(lambda bench=bench: (bench.prepare_chunk(), bench.chunk()), device),
                train_step=profile_ops(bench.train_step, device),
            )
            for bench in benches
            if bench.name in settings.profile_models
        }
    pairs = {
        pair: (models[a], models[b]) for pair, (a, b) in RATIO_PAIRS.items() if a in models and b in models
    }
    return PolicyResults(
        models=models,
        ratios={pair: pair_ratios(a, b) for pair, (a, b) in pairs.items()},
        ratio_ci95={pair: pair_intervals(a, b) for pair, (a, b) in pairs.items()},
        tokens=tokens,
        select_action_steps=select_steps,
        profile=profiles,
    )


def pair_ratios(a: ModelResult, b: ModelResult) -> PairRatios:
    """a / b: ratios of the medians of the timed figures, and of the sizes."""
    return PairRatios(
        chunk_latency=a.chunk_latency_ms.median / b.chunk_latency_ms.median,
        select_action_per_step=a.select_action_ms_per_step.median / b.select_action_ms_per_step.median,
        train_step=a.train_step_ms.median / b.train_step_ms.median,
        params_total=a.params_total / b.params_total,
        params_active_per_token=a.params_active_per_token / b.params_active_per_token,
        chunk_gflops=a.chunk_gflops / b.chunk_gflops,
        train_peak_memory=a.memory.train_peak_mb / b.memory.train_peak_mb,
    )


def pair_intervals(a: ModelResult, b: ModelResult) -> PairIntervals:
    """`stats.ratio_interval` of each timed figure of a / b."""
    return PairIntervals(
        chunk_latency=ratio_interval(a.chunk_latency_ms.samples, b.chunk_latency_ms.samples),
        select_action_per_step=ratio_interval(
            a.select_action_ms_per_step.samples, b.select_action_ms_per_step.samples
        ),
        train_step=ratio_interval(a.train_step_ms.samples, b.train_step_ms.samples),
    )
