"""MEAT's model card: LeRobot's own card for the installed line, with MEAT's section appended.

One builder for every line: `MEATPolicy.generate_model_card` passes it the card LeRobot 0.4's policy method
renders, and the free function LeRobot 0.7's publishing calls passes it that function's card
(`install_meat_model_card`, compat item 9). LeRobot's sections (dataset, features, commands) stay as
LeRobot writes them; MEAT adds what MEAT is, its MoE settings and parameter counts, and the paper.
"""

import copy
import sys
from functools import wraps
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


def parameter_counts_of(config: MEATConfig, policy_class: type) -> dict[str, int]:
    """`parameter_counts` of the `policy_class` (`MEATPolicy`) a config describes, built on the meta device
    (no memory, no weights downloaded: the backbone's pretrained weights do not change its size)."""
    config = copy.deepcopy(config)
    config.pretrained_backbone_weights = None
    with torch.device("meta"):
        return parameter_counts(policy_class(config))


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


def install_meat_model_card(policy_class: type) -> None:
    """Make LeRobot 0.7's publishing append MEAT's section to the card of MEAT policies (compat item 9), whose
    parameters it counts on a `policy_class` (`MEATPolicy`) built for the config.

    Does nothing where `lerobot.common.train_utils` is not imported yet or has no `publish_trained_model`
    (LeRobot 0.4 calls `MEATPolicy.generate_model_card` itself); idempotent: the class of the first call
    counts the parameters of every MEAT card after it.
    """
    train_utils = sys.modules.get("lerobot.common.train_utils")
    if train_utils is None or not hasattr(train_utils, "publish_trained_model"):
        return
    lerobot_generate = train_utils.generate_model_card
    if getattr(lerobot_generate, "renders_meat_cards", False):
        return

    @wraps(lerobot_generate)
    def generate_model_card(model_cfg: Any, cfg: Any = None, dataset_meta: Any = None) -> Any:
        if getattr(model_cfg, "type", None) != "meat":
            return lerobot_generate(model_cfg, cfg=cfg, dataset_meta=dataset_meta)
        lerobot_card = lerobot_generate(model_cfg, cfg=cfg, dataset_meta=dataset_meta)
        return with_meat_section(lerobot_card, model_cfg, parameter_counts_of(model_cfg, policy_class), cfg)

    generate_model_card.renders_meat_cards = True
    train_utils.generate_model_card = generate_model_card


def render_card_with_lerobots_function(
    policy_class: type, model_cfg: MEATConfig, cfg: Any = None, dataset_meta: Any = None
) -> ModelCard:
    """The card LeRobot 0.7's publishing renders for this config (MEAT's section included, compat item 9),
    for `MEATPolicy.generate_model_card` where `PreTrainedPolicy` has no such method to extend."""
    from lerobot.common import train_utils  # noqa: PLC0415 - LeRobot 0.7 only

    install_meat_model_card(policy_class)
    return train_utils.generate_model_card(model_cfg, cfg=cfg, dataset_meta=dataset_meta)
