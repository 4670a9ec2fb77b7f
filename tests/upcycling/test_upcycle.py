"""Sparse upcycling: the upcycled MEAT acts exactly like its ACT at initialization, keeps every ACT weight,
and its experts grow apart once trained; bad inputs are refused."""

import pytest
import torch

from helpers import tiny_config
from lerobot_meat import MEATPolicy
from lerobot_meat.upcycling import UpcyclingError, upcycle


@pytest.mark.parametrize("n_shared_experts", [0, 1])
def test_the_upcycled_policy_acts_exactly_like_act_at_initialization(act, make_batch, n_shared_experts):
    meat = upcycle(act, n_shared_experts=n_shared_experts).eval()
    observation = {k: v for k, v in make_batch().items() if k.startswith("observation")}
    with torch.no_grad():
        torch.testing.assert_close(
            meat.predict_action_chunk(observation), act.predict_action_chunk(observation)
        )
    routed = {moe.router.weight.abs().sum().item() > 0 for moe in meat.moe_modules()}
    assert routed == {True}  # the routers are MEAT's random ones, not zeros


def test_every_act_weight_is_kept_and_every_expert_starts_from_its_ffn(act):
    meat = upcycle(act, n_shared_experts=1, moe_layers=["encoder", "decoder"])
    act_state, meat_state = act.state_dict(), meat.state_dict()
    for name, value in act_state.items():
        if ".layers." in name and (".linear1." in name or ".linear2." in name) and "vae_encoder" not in name:
            layer, ffn, parameter = name.rsplit(".", 2)
            moe = f"{layer}.linear1"
            torch.testing.assert_close(meat_state[f"{moe}.shared_expert.{ffn}.{parameter}"], value)
            expert = meat_state[f"{moe}.experts.3.{ffn}.{parameter}"]
            torch.testing.assert_close(expert, value if ffn == "linear1" else torch.zeros_like(value))
        else:
            torch.testing.assert_close(meat_state[name], value)  # the VAE encoder stays dense ACT here


def test_training_moves_identical_experts_apart(act, make_batch):
    meat = upcycle(act, n_shared_experts=0, moe_layers=["decoder"])
    meat.train()
    optimizer = torch.optim.AdamW(meat.parameters(), lr=1e-3)
    for _ in range(2):
        loss, _ = meat.forward(make_batch(4))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    moe = meat.moe_modules()[0]
    weights = [expert.linear1.weight for expert in moe.experts]
    assert any(not torch.equal(weights[0], other) for other in weights[1:])


def test_noise_breaks_the_symmetry_and_the_equality(act):
    meat = upcycle(act, n_shared_experts=0, noise_std=0.01).eval()
    experts = meat.moe_modules()[0].experts
    assert not torch.equal(experts[0].linear1.weight, experts[1].linear1.weight)


def test_bad_inputs_are_refused(act):
    with pytest.raises(UpcyclingError, match="cannot be set when upcycling"):
        upcycle(act, dim_model=64)
    with pytest.raises(UpcyclingError, match="norm_type must stay 'layernorm'"):
        upcycle(act, norm_type="rmsnorm")
    with pytest.raises(UpcyclingError, match="expected an ACT policy, got MEATPolicy"):
        upcycle(MEATPolicy(tiny_config()))
    with pytest.raises(UpcyclingError, match="noise_std must be >= 0"):
        upcycle(act, noise_std=-1)
    with pytest.raises(ValueError, match="top_k"):  # MEAT's own validation still applies
        upcycle(act, top_k=5)
