"""FFN multiply-accumulates are counted over real forwards, and the dense baseline matches MEAT's."""

import pytest
import torch

from lerobot_meat.bench.flops import count_ffn_macs, policy_ffn_macs
from lerobot_meat.bench.models import build_policy
from lerobot_meat.bench.settings import quick_settings
from lerobot_meat.moe import FeedForward


def test_flop_matched_dense_model_has_meat_active_ffn_flops(quick_run):
    """Counted (FlopCounterMode over real forwards), layer by layer and in total, not computed by formula."""
    meat, act, dense = (quick_run.policies.models[name] for name in ("meat", "act", "dense_act"))
    assert dense.config["dim_feedforward"] == 3 * meat.config["dim_feedforward"]
    assert dense.ffn_macs_per_token_per_layer == meat.ffn_macs_per_token_per_layer
    assert dense.ffn_macs_per_token == meat.ffn_macs_per_token
    # ACT has one expert's width: a third of the active FFN work.
    assert act.ffn_macs_per_token * 3 == meat.ffn_macs_per_token
    # A dense FFN does D*F + F*D MACs per token: the counter agrees with that definition.
    dim, ff = dense.config["dim_model"], dense.config["dim_feedforward"]
    assert dense.ffn_macs_per_token_per_layer[0] == 2 * dim * ff
    # The router is counted apart and is not FFN work; the dense model has none.
    assert meat.router_macs_per_token > 0 and dense.router_macs_per_token == 0
    layer_macs = quick_run.layer.macs_per_token
    assert layer_macs.moe == layer_macs.dense and layer_macs.moe_router > 0


@pytest.mark.parametrize("top_k,n_shared", [(1, 0), (2, 0), (3, 1)])
def test_flop_match_holds_for_other_routings_and_a_skewed_router(top_k, n_shared):
    settings = quick_settings(moe=dict(n_experts=4, top_k=top_k, n_shared_experts=n_shared))
    meat = build_policy("meat", settings)
    dense = build_policy("dense_act", settings)
    assert dense.config.dim_feedforward == settings.transformer_dims["dim_feedforward"] * (top_k + n_shared)
    for moe in meat.moe_modules():  # almost every token to experts 0.. top_k-1: counts must not change
        moe.expert_bias.copy_(torch.tensor([30.0, 20.0, 10.0, 0.0]))
    meat_macs, dense_macs = policy_ffn_macs(meat), policy_ffn_macs(dense)
    assert meat_macs.per_layer == dense_macs.per_layer
    assert len(meat_macs.per_layer) == 3  # VAE encoder, encoder, decoder: one layer each
    assert meat_macs.total == sum(meat_macs.per_layer)


def test_counting_leaves_the_module_in_its_mode():
    ffn = FeedForward.new(8, 16, 0.1, torch.relu).train()
    macs = count_ffn_macs(ffn, dim_model=8)
    assert (macs.ffn, macs.router) == (2 * 8 * 16, 0)
    assert ffn.training
