"""Counted FFN multiply-accumulates per token, for MEAT's MoE layers and ACT's dense FFNs alike.

Counted, not computed from dims: `FlopCounterMode` sees the matmuls that really run, so a MoE's count is
the work of the experts its tokens were routed to, whatever the router did.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from lerobot_meat.moe import FeedForward


@dataclass(frozen=True)
class FfnMacs:
    """MACs per token of one FFN forward: the expert or dense FFN matmuls, and the router's matmul."""

    ffn: float
    router: float


@dataclass(frozen=True)
class PolicyFfnMacs:
    """FFN MACs per token of a policy: per transformer layer, their sum, and the routers' sum.

    All None for a policy without transformer FFNs (Diffusion Policy).
    """

    per_layer: list[float] | None
    total: float | None
    router: float | None


def transformer_layers(policy: ACTPolicy) -> list[nn.Module]:
    """Every transformer layer of an ACT-family policy: VAE encoder (if any), encoder, decoder."""
    model = policy.model
    layers = list(model.vae_encoder.layers) if policy.config.use_vae else []
    return layers + list(model.encoder.layers) + list(model.decoder.layers)


def layer_ffn(layer: nn.Module) -> FeedForward:
    """The FFN sub-layer of an ACT transformer layer as a module, (S, B, D) -> (S, B, D).

    ACT computes it inline as linear2(dropout(activation(linear1(x)))); for MEAT, linear1 is the SparseMoE
    and the other three are identities, so the same wrapper runs either model's FFN exactly as ACT does.
    """
    return FeedForward(layer.linear1, layer.activation, layer.dropout, layer.linear2)


@torch.no_grad()
def count_ffn_macs(ffn: nn.Module, dim_model: int, n_tokens: int = 64, device: str = "cpu") -> FfnMacs:
    """Counted multiply-accumulates per token of one FFN / MoE forward on `n_tokens` random tokens.

    The router is told apart by its module name (`SparseMoE.router`), so its matmul is not FFN work.
    """
    was_training = ffn.training
    ffn.eval()
    x = torch.randn(n_tokens, 1, dim_model, device=device)
    with FlopCounterMode(display=False) as counter:
        ffn(x)
    ffn.train(was_training)
    total = counter.get_total_flops()
    router = sum(
        sum(counts.values()) for name, counts in counter.get_flop_counts().items() if name.endswith(".router")
    )
    # A multiply-accumulate is two FLOPs.
    return FfnMacs(ffn=(total - router) / 2 / n_tokens, router=router / 2 / n_tokens)


def policy_ffn_macs(policy: PreTrainedPolicy) -> PolicyFfnMacs:
    """FFN MACs per token for each transformer layer of an ACT-family policy."""
    if not isinstance(policy, ACTPolicy):
        return PolicyFfnMacs(per_layer=None, total=None, router=None)
    device = str(next(policy.parameters()).device)
    dim = policy.config.dim_model
    counts = [count_ffn_macs(layer_ffn(layer), dim, device=device) for layer in transformer_layers(policy)]
    per_layer = [c.ffn for c in counts]
    return PolicyFfnMacs(per_layer=per_layer, total=sum(per_layer), router=sum(c.router for c in counts))
