"""MEAT's model card: what MEAT is, its MoE settings and parameter counts, the paper, how to load it.

Rendered by `MEATPolicy.generate_model_card` where LeRobot calls the policy's method (0.4), and by the
free function LeRobot 0.7's publishing calls, through `compat.install_meat_model_card`.
"""

import copy
from importlib.resources import files
from typing import Any

import torch
from huggingface_hub import ModelCard, ModelCardData

from lerobot_meat.configuration_meat import MEATConfig

PAPER_URL = "https://doi.org/10.1016/j.robot.2026.105616"


def parameter_counts(policy: Any) -> dict[str, int]:
    """Total parameters of a `MEATPolicy` and the parameters one token touches (every routed expert it skips
    is excluded)."""
    total = sum(param.numel() for param in policy.parameters())
    inactive = 0
    for moe in policy.moe_modules():
        per_expert = sum(param.numel() for param in moe.experts[0].parameters())
        inactive += (moe.n_experts - moe.top_k) * per_expert
    return {"total": total, "active_per_token": total - inactive}


def parameter_counts_of(config: MEATConfig) -> dict[str, int]:
    """`parameter_counts` of the policy a config describes, built on the meta device (no memory, no weights
    downloaded: the backbone's pretrained weights do not change its size)."""
    from lerobot_meat.modeling_meat import MEATPolicy  # noqa: PLC0415 - modeling imports this module

    config = copy.deepcopy(config)
    config.pretrained_backbone_weights = None
    with torch.device("meta"):
        return parameter_counts(MEATPolicy(config))


def meat_model_card(
    config: MEATConfig,
    counts: dict[str, int],
    dataset_repo_id: str | None,
    license: str | None,
    tags: list[str] | None,
    cfg: Any = None,
) -> ModelCard:
    """The card of a MEAT policy; `cfg` (LeRobot's train config, when known) adds its steps and batch size."""
    card_data = ModelCardData(
        license=license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted(set(tags or []) | {"robotics", "lerobot", "meat", "mixture-of-experts", "act"}),
        model_name="meat",
        datasets=dataset_repo_id,
    )
    on_dataset = f" on `{dataset_repo_id}`" if dataset_repo_id else ""
    training = (
        f"Trained for {cfg.steps} steps at batch size {cfg.batch_size}{on_dataset}."
        if cfg is not None and getattr(cfg, "steps", None)
        else f"Trained{on_dataset}."
    )
    template = files("lerobot_meat").joinpath("templates/meat_modelcard_template.md").read_text("utf-8")
    card = ModelCard.from_template(
        card_data,
        template_str=template,
        paper_url=PAPER_URL,
        n_experts=config.n_experts,
        top_k=config.top_k,
        n_shared_experts=config.n_shared_experts,
        moe_layers=", ".join(config.moe_layers),
        load_balancing=config.load_balancing,
        router_aux_loss_coef=config.router_aux_loss_coef,
        norm_type=config.norm_type,
        total_params_m=f"{counts['total'] / 1e6:.1f}",
        active_params_m=f"{counts['active_per_token'] / 1e6:.1f}",
        training=training,
    )
    card.validate()
    return card
