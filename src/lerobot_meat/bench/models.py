"""The models under test, their shared random inputs and their optimizer.

Diffusion Policy is imported only when it is benchmarked: from LeRobot 0.6 on it needs the
`lerobot[diffusion]` extra, and the ACT-family benchmark should not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE
from torch import Tensor

from lerobot_meat.bench.settings import BenchmarkSettings
from lerobot_meat.compat import DIFFUSION_DEFAULTS_OF_LEROBOT_0_4
from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.modeling_meat import MEATPolicy

TEMPORAL_ENSEMBLE_COEFF = 0.01  # ACT's original value, also the paper's deployment setting
DIFFUSION_INSTALL = 'pip install "lerobot[diffusion]"'


class DiffusionUnavailableError(ImportError):
    """LeRobot's Diffusion Policy does not import here (LeRobot 0.6+ without the `diffusion` extra)."""


def diffusion_classes() -> tuple[type, type]:
    """LeRobot's (DiffusionConfig, DiffusionPolicy), or a `DiffusionUnavailableError` that says what to do."""
    try:
        from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    except ImportError as error:
        raise DiffusionUnavailableError(
            f"benchmarking the diffusion model needs LeRobot's Diffusion Policy, which does not import here "
            f'({error}). Install this package\'s `bench` extra (pip install -e ".[bench]" in a checkout), '
            f"which is LeRobot's diffusion extra ({DIFFUSION_INSTALL}), or leave the model out with "
            "--models='[meat,act,dense_act]'."
        ) from error
    return DiffusionConfig, DiffusionPolicy


def check_models_importable(settings: BenchmarkSettings) -> None:
    """Raise `DiffusionUnavailableError` now, before anything is built or timed, rather than later."""
    if settings.benchmarks_diffusion:
        diffusion_classes()


def features(settings: BenchmarkSettings) -> dict[str, Any]:
    """`input_features` / `output_features` of every model: the cameras, the state, the action."""
    height, width = settings.image_size
    inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, height, width)) for key in settings.camera_keys}
    inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, (settings.state_dim,))
    return {
        "input_features": inputs,
        "output_features": {ACTION: PolicyFeature(FeatureType.ACTION, (settings.action_dim,))},
    }


def dense_feedforward_dim(settings: BenchmarkSettings) -> int:
    """FFN width of the FLOP-matched dense ACT: one dense FFN doing the work of MEAT's active experts."""
    moe = settings.moe
    return settings.transformer_dims["dim_feedforward"] * (moe["top_k"] + moe["n_shared_experts"])


def build_policy(name: str, settings: BenchmarkSettings) -> PreTrainedPolicy:
    """One benchmark model, freshly initialized (seeded), in eval mode on `settings.device`."""
    common = dict(
        **features(settings),
        device=settings.device,
        # No downloads here (offline); the weights' values do not change the speed.
        pretrained_backbone_weights=None,
    )
    act_common = dict(
        common,
        **settings.transformer_dims,
        chunk_size=settings.chunk_size,
        # As deployed in the paper: a query every step, actions averaged over overlapping chunks.
        n_action_steps=1,
        temporal_ensemble_coeff=TEMPORAL_ENSEMBLE_COEFF,
    )
    torch.manual_seed(settings.seed)
    if name == "meat":
        policy: PreTrainedPolicy = MEATPolicy(MEATConfig(**act_common, **settings.moe))
    elif name == "act":
        policy = ACTPolicy(ACTConfig(**act_common))
    elif name == "dense_act":
        policy = ACTPolicy(ACTConfig(**{**act_common, "dim_feedforward": dense_feedforward_dim(settings)}))
    elif name == "diffusion":
        diffusion_config, diffusion_policy = diffusion_classes()
        # The same Diffusion Policy on LeRobot 0.4 and 0.6, whose defaults differ (see lerobot_meat.compat).
        values = {**DIFFUSION_DEFAULTS_OF_LEROBOT_0_4, **common, **settings.diffusion_overrides}
        policy = diffusion_policy(diffusion_config(**values))
    else:
        raise ValueError(f"unknown model {name!r}")
    return policy.to(settings.device).eval()


def config_summary(name: str, policy: PreTrainedPolicy) -> dict[str, Any]:
    """The config values that set a model's cost, for the results."""
    config = policy.config
    if name == "diffusion":
        keys = ["down_dims", "n_obs_steps", "horizon", "n_action_steps", "num_train_timesteps"]
        summary = {key: getattr(config, key) for key in keys}
        summary["denoising_steps"] = policy.diffusion.num_inference_steps
        summary["vision_backbone"] = config.vision_backbone
        return summary
    keys = ["dim_model", "n_heads", "dim_feedforward", "n_encoder_layers", "n_decoder_layers"]
    keys += ["n_vae_encoder_layers", "chunk_size", "vision_backbone", "temporal_ensemble_coeff"]
    if isinstance(config, MEATConfig):
        keys += ["n_experts", "top_k", "n_shared_experts", "moe_layers"]
    return {key: getattr(config, key) for key in keys}


@dataclass
class BenchmarkInputs:
    """The same random observations and actions for every model.

    Attributes:
        observation: batch-1 observation, {camera: (1, 3, H, W), state: (1, S)}.
        diffusion_observation: the same, in Diffusion's stacked layout {state: (1, S),
            "observation.images": (1, n_cameras, 3, H, W)}, as its `select_action` builds it.
        act_batch: training batch for the ACT family, {camera: (B, 3, H, W), state: (B, S),
            action: (B, chunk, A), action_is_pad: (B, chunk)}.
        diffusion_batch: training batch for Diffusion, {camera: (B, n_obs, 3, H, W), state: (B, n_obs, S),
            action: (B, horizon, A), action_is_pad: (B, horizon)}: the newest frame is act_batch's frame.
    """

    observation: dict[str, Tensor]
    diffusion_observation: dict[str, Tensor]
    act_batch: dict[str, Tensor]
    diffusion_batch: dict[str, Tensor]


def make_inputs(settings: BenchmarkSettings, n_obs_steps: int, horizon: int) -> BenchmarkInputs:
    """Seeded random images in [0, 1], states and actions, on `settings.device` (see `BenchmarkInputs`).

    n_obs_steps / horizon are Diffusion's observation history and action horizon; the ACT family uses the
    newest frame and the first `chunk_size` actions of the same tensors.
    """
    device = torch.device(settings.device)
    generator = torch.Generator().manual_seed(settings.seed)
    batch, (height, width) = settings.batch_size, settings.image_size
    steps = max(n_obs_steps, 1)
    length = max(settings.chunk_size, horizon)
    frames = {
        key: torch.rand(batch, steps, 3, height, width, generator=generator) for key in settings.camera_keys
    }
    states = torch.randn(batch, steps, settings.state_dim, generator=generator)
    actions = torch.randn(batch, length, settings.action_dim, generator=generator)

    def on_device(tensors: dict[str, Tensor]) -> dict[str, Tensor]:
        return {key: value.to(device) for key, value in tensors.items()}

    observation = {key: frames[key][:1, -1] for key in settings.camera_keys}
    observation[OBS_STATE] = states[:1, -1]
    diffusion_observation = {
        OBS_STATE: states[:1, -1],
        OBS_IMAGES: torch.stack([observation[key] for key in settings.camera_keys], dim=-4),
    }
    act_batch = {key: frames[key][:, -1] for key in settings.camera_keys}
    act_batch |= {
        OBS_STATE: states[:, -1],
        ACTION: actions[:, : settings.chunk_size],
        "action_is_pad": torch.zeros(batch, settings.chunk_size, dtype=torch.bool),
    }
    diffusion_batch = {key: frames[key][:, -steps:] for key in settings.camera_keys}
    diffusion_batch |= {
        OBS_STATE: states[:, -steps:],
        ACTION: actions[:, :horizon],
        "action_is_pad": torch.zeros(batch, horizon, dtype=torch.bool),
    }
    return BenchmarkInputs(
        *(on_device(d) for d in (observation, diffusion_observation, act_batch, diffusion_batch))
    )


def make_optimizer(policy: PreTrainedPolicy, implementation: str) -> torch.optim.Optimizer:
    """AdamW over the policy's own parameter groups, with its config's lr / weight decay."""
    config = policy.config
    flags = {"fused": {"fused": True}, "foreach": {"foreach": True}, "for-loop": {"foreach": False}}
    return torch.optim.AdamW(
        policy.get_optim_params(),
        lr=config.optimizer_lr,
        weight_decay=config.optimizer_weight_decay,
        **flags[implementation],
    )
