"""MEAT policy: LeRobot's ACT whose transformer feed-forward sub-layers are sparse MoE layers.

`MEATPolicy` builds ACT's model unchanged, then swaps the FFN of every layer in the stacks named by
`config.moe_layers` for a `SparseMoE` (and, with `norm_type="rmsnorm"`, every LayerNorm for an RMSNorm).
ACT's own forward code runs as is; MEAT only adds the router losses, the routing outputs and the
aux-free bias update.
"""

import json
from pathlib import Path
from typing import Any

import torch
from huggingface_hub import ModelCard
from lerobot.policies.act.modeling_act import ACT, ACTPolicy, get_activation_fn
from lerobot.utils.constants import PRETRAINED_MODEL_DIR, TRAINING_STATE_DIR
from torch import Tensor, nn

from lerobot_meat.checkpoints import CheckedWeights
from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.extras import missing_extra
from lerobot_meat.model_card import (
    install_meat_model_card,
    parameter_counts,
    render_card_with_lerobots_function,
    with_meat_section,
)
from lerobot_meat.moe import FeedForward, SparseMoE
from lerobot_meat.routing_health import HEALTH_KEYS, CollapseMonitor, routing_health_tensors

# Stacks whose tokens end with the action chunk, so `action_is_pad` marks their trailing tokens.
_STACKS_ENDING_WITH_ACTIONS = ("vae_encoder", "decoder")
# LoRA's default targets: every routed and shared expert's two linears and ACT's attention blocks (PEFT
# adapts a whole `nn.MultiheadAttention`; its `out_proj` alone is read by weight, so an adapter there would
# be skipped).
# The router stays frozen: see `_get_default_peft_targets`.
PEFT_TARGET_MODULES = r".*\.(experts\.\d+|shared_expert)\.linear[12]|.*\.(self_attn|multihead_attn)"
# The collapse monitor's counters, beside LeRobot's optimizer and scheduler state in a training checkpoint.
COLLAPSE_MONITOR_STATE_FILE = "meat_collapse_monitor.json"


def _identity(x: Tensor) -> Tensor:
    return x


def _transformer_stacks(model: ACT) -> dict[str, nn.Module]:
    stacks = {"encoder": model.encoder, "decoder": model.decoder}
    if model.config.use_vae:
        stacks["vae_encoder"] = model.vae_encoder
    return stacks


def install_moe_layers(model: ACT, config: MEATConfig) -> None:
    """Replace the FFN of every layer in `config.moe_layers` by a `SparseMoE`, in place.

    ACT computes its FFN inline as `linear2(dropout(activation(linear1(x))))`. The MoE block takes the
    `linear1` slot and the other three become identities, so ACT's layer forward is reused unchanged.
    With `n_shared_experts=1` ACT's original FFN (its weights and init) is kept as the shared expert.

    That slot is why the state-dict keys read `model.decoder.layers.3.linear1.experts.1.linear1.weight`:
    `layers.3.linear1` is the MoE block in ACT's FFN slot, `experts.1.linear1` the first linear layer of its
    second routed expert; `...linear1.router.weight`, `...linear1.shared_expert.*` and
    `...linear1.expert_bias` are the router, the shared expert and the aux-free bias. Checkpoints depend on
    these names, so they stay as they are.
    """
    activation = get_activation_fn(config.feedforward_activation)
    stacks = _transformer_stacks(model)
    for stack_name in config.moe_layers:
        for layer_index, layer in enumerate(stacks[stack_name].layers):
            shared = (
                FeedForward(layer.linear1, layer.activation, layer.dropout, layer.linear2)
                if config.n_shared_experts
                else None
            )
            experts = [
                FeedForward.new(config.dim_model, config.dim_feedforward, config.dropout, activation)
                for _ in range(config.n_experts)
            ]
            moe = SparseMoE(experts, config.dim_model, config.top_k, shared, stack_name, layer_index)
            if stack_name in ("encoder", "decoder"):
                # ACT Xavier-initializes these two stacks (ACT._reset_parameters); match it for new weights.
                for name, param in moe.named_parameters():
                    if param.dim() > 1 and not name.startswith("shared_expert."):
                        nn.init.xavier_uniform_(param)
            layer.linear1 = moe
            layer.activation = _identity
            layer.dropout = nn.Identity()
            layer.linear2 = nn.Identity()


def replace_layer_norms_with_rms_norms(module: nn.Module) -> None:
    """Swap every `nn.LayerNorm` below `module` for an `nn.RMSNorm` of the same shape and eps, in place."""
    for name, child in module.named_children():
        if isinstance(child, nn.LayerNorm):
            setattr(module, name, nn.RMSNorm(child.normalized_shape, eps=child.eps))
        else:
            replace_layer_norms_with_rms_norms(child)


class MEATPolicy(CheckedWeights, ACTPolicy):
    """Mixture-of-Experts Action Chunking Transformer (MEAT) policy.

    Trains, evaluates, saves and loads exactly like `ACTPolicy`; `forward` adds the load-balancing loss and
    routing health figures, `update` (called by `lerobot-train` after each optimizer step) applies the
    auxiliary-loss-free bias update.
    """

    config_class = MEATConfig
    name = "meat"

    def __init__(self, config: MEATConfig, **kwargs):
        super().__init__(config, **kwargs)
        if config.norm_type == "rmsnorm":
            for stack in _transformer_stacks(self.model).values():
                replace_layer_norms_with_rms_norms(stack)
        install_moe_layers(self.model, config)
        self.collapse_monitor = CollapseMonitor(threshold=1.1, patience=config.collapse_warning_steps)
        # (layer names, (L,) effective experts) of a compiled training forward, for `update` to check.
        self._pending_effective_experts: tuple[list[str], Tensor] | None = None

    def moe_modules(self) -> list[SparseMoE]:
        """Every `SparseMoE` of the model: VAE encoder, encoder, then decoder layers, in layer order."""
        return [module for module in self.modules() if isinstance(module, SparseMoE)]

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """ACT's loss + `router_aux_loss_coef` * mean load-balancing loss (when `load_balancing="aux_loss"`).

        The balancing term is a training objective: in eval mode (`lerobot-train`'s held-out `eval_loss`) the
        loss is ACT's alone, so MEAT's eval loss compares with ACT's, and the term is only reported.
        The returned dict adds `router_aux_loss` and, over MoE layers, the mean and worst normalized entropy
        of expert usage and the fewest effective experts (1 = collapsed onto one expert, N = uniform).
        """
        moes = self.moe_modules()
        action_is_pad = batch.get("action_is_pad")
        for moe in moes:
            moe.last_routing = None  # the VAE encoder does not run outside training
            if moe.stack in _STACKS_ENDING_WITH_ACTIONS:
                moe.trailing_pad_mask = action_is_pad
        # No try/finally: torch.compile cannot resume after ACT's own graph breaks inside a try block and
        # would run this whole method eager. A forward that raises leaves the masks set until the next one.
        loss, loss_dict = super().forward(batch)
        for moe in moes:
            moe.trailing_pad_mask = None

        decisions = [moe.last_routing for moe in moes if moe.last_routing is not None]
        if not decisions:  # e.g. only the VAE encoder is MoE and it did not run (eval mode)
            return loss, loss_dict
        aux_loss = torch.stack([decision.load_balancing_loss() for decision in decisions]).mean()
        if self.config.load_balancing == "aux_loss" and self.training:
            loss = loss + self.config.router_aux_loss_coef * aux_loss
        figures, effective_experts = routing_health_tensors(decisions)
        names = [f"{decision.stack}.{decision.layer_index}" for decision in decisions]
        if torch.compiler.is_compiling():
            # A traced forward keeps the figures as 0-d tensors (reading them would break the graph) and
            # leaves the collapse monitor's host-side step to `update`.
            loss_dict["router_aux_loss"] = aux_loss.detach()
            loss_dict.update(zip(HEALTH_KEYS, figures.unbind(), strict=True))
            if self.training:
                self._pending_effective_experts = (names, effective_experts.detach())
            return loss, loss_dict
        # Eager: one host read for every logged figure.
        values = torch.cat([aux_loss.detach()[None], figures, effective_experts]).tolist()
        loss_dict["router_aux_loss"] = values[0]
        loss_dict.update(zip(HEALTH_KEYS, values[1:4], strict=True))
        if self.training:
            self._update_collapse_monitor(names, values[4:])
        return loss, loss_dict

    def _update_collapse_monitor(self, names: list[str], effective_experts: list[float]) -> None:
        if _is_main_process():
            self.collapse_monitor.update(dict(zip(names, effective_experts, strict=True)))

    def wrap_with_peft(self, *args: Any, **kwargs: Any) -> Any:
        """LeRobot's PEFT wrapping (`lerobot-train --peft.*`), with the extra to install named if PEFT is
        missing."""
        try:
            import peft  # noqa: F401, PLC0415 - an optional extra
        except ImportError as error:
            raise missing_extra("peft", error) from error
        return super().wrap_with_peft(*args, **kwargs)

    def _get_default_peft_targets(self) -> dict[str, Any]:
        """`--peft.method_type=LORA` needs no target list: adapters on the experts and the attention.

        The router and its aux-free bias are frozen under PEFT (`update` leaves the bias alone): a fine-tuned
        policy routes as the pretrained one does and the base checkpoint holds all of its routing, so the
        adapter plus the base is the fine-tuned policy exactly. `--peft.full_training_modules='[router]'`
        trains the routers in full (saved with the adapter) for a task that needs other routing.
        """
        return {"target_modules": PEFT_TARGET_MODULES}

    def update(self) -> None:
        """After an optimizer step: the collapse check of a compiled forward, and the aux-free bias update.

        Aux-free balancing moves each MoE layer's expert bias toward balance (not under PEFT, whose adapters
        hold no buffer: the bias stays the base checkpoint's).
        """
        pending, self._pending_effective_experts = self._pending_effective_experts, None
        if pending is not None:
            names, effective_experts = pending
            self._update_collapse_monitor(names, effective_experts.tolist())
        if self.config.load_balancing != "aux_free" or self.config.use_peft:
            return
        for moe in self.moe_modules():
            moe.update_expert_bias(self.config.aux_free_bias_update_rate)

    def _save_pretrained(self, save_directory: Path) -> None:
        """LeRobot's save; inside a training checkpoint (`<step>/pretrained_model/`) also the collapse
        monitor's counters, into `<step>/training_state/` where `--resume=true` finds them."""
        super()._save_pretrained(save_directory)
        state_file = _collapse_monitor_state_file(save_directory)
        if state_file is not None and _is_main_process():
            state_file.parent.mkdir(parents=True, exist_ok=True)
            state_file.write_text(json.dumps(self.collapse_monitor.state_dict()))

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, *args: Any, **kwargs: Any) -> "MEATPolicy":
        """LeRobot's load; from a training checkpoint (what `--resume=true` loads), the collapse monitor goes
        on from its saved counters."""
        policy = super().from_pretrained(pretrained_name_or_path, *args, **kwargs)
        state_file = _collapse_monitor_state_file(Path(pretrained_name_or_path))
        if state_file is not None and state_file.is_file():
            policy.collapse_monitor.load_state_dict(json.loads(state_file.read_text()))
        return policy

    def generate_model_card(
        self,
        dataset_repo_id: str,
        model_type: str,
        license: str | None,
        tags: list[str] | None,
        cfg: Any = None,
        dataset_meta: Any = None,
    ) -> ModelCard:
        """LeRobot's card with MEAT's section (`lerobot_meat.model_card`): LeRobot 0.4 asks the policy for
        it (with the first four arguments); on 0.7 this renders what 0.7's publishing renders.

        `cfg` (the training config, whose steps and batch size MEAT's section then states) and `dataset_meta`
        are accepted for callers that pass them.
        """
        lerobot_method = getattr(super(), "generate_model_card", None)
        if lerobot_method is None:  # LeRobot 0.7 renders cards with a free function (compat item 9)
            return render_card_with_lerobots_function(type(self), self.config, cfg, dataset_meta)
        lerobot_card = lerobot_method(dataset_repo_id, model_type, license, tags)
        return with_meat_section(lerobot_card, self.config, parameter_counts(self), cfg)

    def push_to_hub(self, *args: Any, **kwargs: Any) -> Any:
        """Hub push of the weights and config; on LeRobot 0.7 publishing renders the card right after this,
        so MEAT's card renderer is put in place first (`model_card.install_meat_model_card`)."""
        install_meat_model_card(type(self))
        return super().push_to_hub(*args, **kwargs)


def _collapse_monitor_state_file(pretrained_dir: Path) -> Path | None:
    """Where a training checkpoint keeps the monitor's counters; None outside LeRobot's checkpoint layout."""
    if pretrained_dir.name != PRETRAINED_MODEL_DIR:
        return None
    return pretrained_dir.parent / TRAINING_STATE_DIR / COLLAPSE_MONITOR_STATE_FILE


def _is_main_process() -> bool:
    return not (torch.distributed.is_available() and torch.distributed.is_initialized()) or (
        torch.distributed.get_rank() == 0
    )
