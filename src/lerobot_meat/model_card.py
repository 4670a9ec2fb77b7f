"""MEAT's model card: LeRobot's own card for the installed line, with MEAT's section appended.

One builder for every line: `MEATPolicy.generate_model_card` passes it the card LeRobot 0.4's policy method
renders, and the free function LeRobot 0.7's publishing calls passes it that function's card
(`compat.install_meat_model_card`). LeRobot's sections (dataset, features, commands) stay as LeRobot writes
them; MEAT adds what MEAT is, its MoE settings and parameter counts, and the paper.
"""

import copy
from importlib.resources import files
from typing import Any

import jinja2
import torch
from huggingface_hub import ModelCard

from lerobot_meat.configuration_meat import MEATConfig

PAPER_URL = "https://doi.org/10.1016/j.robot.2026.105616"
MEAT_TAGS = ("meat", "mixture-of-experts", "act")
# LeRobot 0.4's template has no summary for a policy type it does not ship: MEAT's replaces that line.
_UNKNOWN_TYPE_LINE = "_Model type not recognized — please update this template._"
_SUMMARY = (
    "**MEAT** is ACT with sparse Mixture-of-Experts feed-forward layers: see "
    "[its section](#meat-mixture-of-experts-action-chunking-transformer) below."
)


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


def meat_section(config: MEATConfig, counts: dict[str, int], cfg: Any = None) -> str:
    """MEAT's Markdown section; `cfg` (LeRobot's train config, when known) adds its steps, batch size and
    dataset."""
    dataset_repo_id = getattr(getattr(cfg, "dataset", None), "repo_id", None)
    on_dataset = f" on `{dataset_repo_id}`" if dataset_repo_id else ""
    training = (
        f"Trained for {cfg.steps} steps at batch size {cfg.batch_size}{on_dataset}."
        if cfg is not None and getattr(cfg, "steps", None)
        else "Trained with LeRobot."
    )
    template = files("lerobot_meat").joinpath("templates/meat_modelcard_section.md").read_text("utf-8")
    return jinja2.Template(template, keep_trailing_newline=True).render(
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
        repo_id=config.repo_id or "<user>/<repo>",
    )


def with_meat_section(
    lerobot_card: ModelCard, config: MEATConfig, counts: dict[str, int], cfg: Any = None
) -> ModelCard:
    """LeRobot's card (metadata and sections as LeRobot rendered them) + MEAT's section and tags."""
    body = lerobot_card.text.replace(_UNKNOWN_TYPE_LINE, _SUMMARY).rstrip()
    section = meat_section(config, counts, cfg)
    card = ModelCard(f"---\n{lerobot_card.data.to_yaml()}\n---\n{body}\n\n{section}")
    card.data.tags = sorted(set(card.data.tags or []) | set(MEAT_TAGS))
    return card
