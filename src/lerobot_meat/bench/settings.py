"""What the benchmark runs and how: `BenchmarkSettings`, the paper's dims and the tiny `--quick=true` dims."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from lerobot_meat.configuration_meat import MEATConfig

MODEL_NAMES = ("meat", "act", "dense_act", "diffusion")
MODEL_LABELS = {
    "meat": "MEAT",
    "act": "ACT",
    "dense_act": "Dense ACT (FLOP-matched)",
    "diffusion": "Diffusion Policy",
}
OPTIMIZERS = ("fused", "foreach", "for-loop")

# The paper's Table 11 dims are MEATConfig's defaults; ACT and the dense baseline get the same values
# (ACTConfig's own default n_decoder_layers is 1).
_MEAT_DEFAULTS = MEATConfig.__dataclass_fields__
PAPER_TRANSFORMER_DIMS: dict[str, Any] = {
    name: _MEAT_DEFAULTS[name].default
    for name in ("dim_model", "n_heads", "dim_feedforward", "n_encoder_layers", "n_decoder_layers",
                 "n_vae_encoder_layers", "latent_dim")
}  # fmt: skip
PAPER_MOE: dict[str, Any] = {
    name: _MEAT_DEFAULTS[name].default for name in ("n_experts", "top_k", "n_shared_experts")
}
# --quick=true: tiny dims so the whole benchmark runs in seconds (smoke tests, not figures).
QUICK_TRANSFORMER_DIMS: dict[str, Any] = dict(
    dim_model=32,
    n_heads=2,
    dim_feedforward=64,
    n_encoder_layers=1,
    n_decoder_layers=1,
    n_vae_encoder_layers=1,
    latent_dim=8,
)
QUICK_IMAGE_SIZE = (32, 32)
QUICK_DIFFUSION: dict[str, Any] = dict(
    down_dims=(16, 32), diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8, num_inference_steps=3
)


@dataclass
class BenchmarkSettings:
    """What to benchmark and how. `quick_settings()` gives the tiny smoke-test variant.

    Attributes:
        device: "cpu" or "cuda" (or "cuda:N").
        image_size: (H, W) of every camera image.
        cameras: camera names; each becomes the feature `observation.images.<name>`.
        state_dim / action_dim: sizes of `observation.state` and `action`.
        chunk_size: ACT-family action chunk length.
        batch_size: batch of the training step (inference is always batch 1, as deployed).
        repetitions: timed repetitions per figure and model (interleaved across models).
        warmup: untimed chunk calls, training steps and `select_action` episodes of each model before timing
            (one more chunk call and training step, instrumented for FLOPs / memory, always run).
        act_select_steps: consecutive `select_action` calls per repetition for the ACT family (each one
            queries the model and updates the temporal ensemble, so every step costs the same).
        diffusion_select_cycles: Diffusion queries once per n_action_steps calls; each repetition times this
            many whole queue cycles, so the per-step mean is its exact amortized cost.
        layer_repetitions: timed repetitions of the layer micro-benchmark.
        layer_batches: batch sizes of the layer micro-benchmark (tokens = 100 * batch decoder, 302 * batch
            encoder); None = batch 1 (inference as deployed) and `batch_size` (training).
        optimizer: AdamW implementation for every model: "fused", "foreach" or "for-loop" (LeRobot's default
            on CPU is the for-loop one; fused is what one would use for speed on both CPU and CUDA).
        threads: torch.set_num_threads value; None keeps PyTorch's default.
        models: which of MODEL_NAMES to run.
        transformer_dims / moe / diffusion_overrides: model dims (paper values unless --quick=true).
        layer_dims: (dim_model, dim_feedforward) of the layer micro-benchmark.
        run_policies / run_layer: which parts to run.
        quick: tiny dims (recorded in the output so nobody mistakes smoke numbers for figures).
        seed: seeds the weights and the inputs.
        progress: show a tqdm progress bar.
        profile: after timing, run torch.profiler over one chunk and one training step of each model in
            `profile_models`, and over the MoE / dense layers at batch-1 decoder tokens; op tables go in the
            output (where the time goes, e.g. why a ratio target is missed).
        profile_models: the models `profile` covers (Diffusion's 100-step chunk is slow to profile).
        lerobot_cuda_flags: on CUDA, run with the backend flags lerobot-train and lerobot-eval set
            (`torch.backends.cudnn.benchmark` and TF32 matmuls), so the figures are those of a real run;
            False keeps PyTorch's defaults (full-fp32 matmuls, no cuDNN autotuning). No effect on the CPU.
    """

    device: str = "cpu"
    image_size: tuple[int, int] = (480, 640)
    cameras: tuple[str, ...] = ("top",)
    state_dim: int = 14
    action_dim: int = 14
    chunk_size: int = 100
    batch_size: int = 2
    repetitions: int = 5
    warmup: int = 1
    act_select_steps: int = 4
    diffusion_select_cycles: int = 1
    layer_repetitions: int = 20
    layer_batches: tuple[int, ...] | None = None
    optimizer: str = "fused"
    threads: int | None = None
    models: tuple[str, ...] = MODEL_NAMES
    transformer_dims: dict[str, Any] = field(default_factory=lambda: dict(PAPER_TRANSFORMER_DIMS))
    moe: dict[str, Any] = field(default_factory=lambda: dict(PAPER_MOE))
    diffusion_overrides: dict[str, Any] = field(default_factory=dict)
    layer_dims: tuple[int, int] = (512, 3200)
    run_policies: bool = True
    run_layer: bool = True
    quick: bool = False
    seed: int = 0
    progress: bool = True
    profile: bool = False
    profile_models: tuple[str, ...] = ("meat", "dense_act")
    lerobot_cuda_flags: bool = True

    def __post_init__(self) -> None:
        self._check_device()
        unknown = [name for name in self.models if name not in MODEL_NAMES]
        if unknown or not self.models:
            raise ValueError(
                f"--models must be a non-empty subset of {list(MODEL_NAMES)}, got {list(self.models)}"
            )
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"--optimizer must be fused, foreach or for-loop, got {self.optimizer!r}")
        if self.repetitions < 1 or self.layer_repetitions < 1 or self.batch_size < 1 or self.warmup < 0:
            raise ValueError(
                "--repetitions, --layer_repetitions and --batch_size must be >= 1, --warmup >= 0"
            )

    def _check_device(self) -> None:
        # Fail here, not minutes later inside model construction (LeRobot's configs would even fall back to
        # the CPU with a warning, and the timings would silently be CPU timings).
        allowed = f"--device must be cpu, cuda or cuda:N, got {self.device!r}"
        try:
            device = torch.device(self.device)
        except RuntimeError as error:
            raise ValueError(allowed) from error
        if device.type not in ("cpu", "cuda"):
            raise ValueError(allowed)
        if device.type == "cuda":
            if not torch.cuda.is_available():
                raise ValueError(f"--device={self.device}: CUDA is not available here; use --device=cpu")
            if device.index is not None and device.index >= torch.cuda.device_count():
                raise ValueError(
                    f"--device={self.device}: there are only {torch.cuda.device_count()} CUDA device(s)"
                )

    @property
    def camera_keys(self) -> list[str]:
        return [f"observation.images.{name}" for name in self.cameras]

    @property
    def benchmarks_diffusion(self) -> bool:
        return self.run_policies and "diffusion" in self.models


def quick_settings(**overrides: Any) -> BenchmarkSettings:
    """Tiny dims, few repetitions: exercises every code path in seconds. Numbers are meaningless."""
    values: dict[str, Any] = dict(
        image_size=QUICK_IMAGE_SIZE,
        chunk_size=10,
        batch_size=2,
        repetitions=2,
        warmup=0,
        act_select_steps=2,
        layer_repetitions=2,
        transformer_dims=dict(QUICK_TRANSFORMER_DIMS),
        diffusion_overrides=dict(QUICK_DIFFUSION),
        layer_dims=(32, 64),
        quick=True,
        progress=False,
        # Tiny ops gain nothing from a second thread, and OpenMP threads that must wait for a core another
        # process holds make a smoke run several times slower.
        threads=1,
    )
    values.update(overrides)
    return BenchmarkSettings(**values)
