"""`lerobot_meat.routing.recorder` on a tiny MEAT model: the recorder's usage counts against the MoE layers'
own last routing, padding masks, when records are made, token roles, hook removal, and the reservoir sample
of hidden states."""

import numpy as np
import pytest
import torch

from helpers import IMAGE_SHAPE, STATE_DIM, tiny_config
from lerobot_meat import MEATPolicy
from lerobot_meat.routing.recorder import RoutingRecorder, StepContext, _Reservoir, token_roles


def observation_batch(batch_size: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "observation.images.top": torch.rand(batch_size, 3, IMAGE_SHAPE[0], IMAGE_SHAPE[1], generator=g),
        "observation.state": torch.randn(batch_size, STATE_DIM, generator=g),
    }


def tiny_policy(**overrides) -> MEATPolicy:
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(n_encoder_layers=2, n_decoder_layers=2, **overrides))
    policy.eval()
    return policy


def test_recorder_usage_equals_a_direct_computation_from_last_routing():
    policy = tiny_policy()
    n = policy.config.n_experts
    direct_topk = {}
    direct_top1 = {}
    per_record = []  # (layer, record id, v_r computed directly)
    with RoutingRecorder(policy, hidden_samples=7, seed=0) as recorder:
        for step in range(4):
            recorder.begin_step([StepContext(episode=b, step=step) for b in range(3)])
            chunk = policy.predict_action_chunk(observation_batch(3, seed=step))
            assert recorder.end_step(chunk[:, 0])
            for moe in policy.moe_modules():
                decision = moe.last_routing
                if decision is None:
                    continue
                name = f"{moe.stack}.{moe.layer_index}"
                topk = torch.bincount(decision.expert_indices.flatten(), minlength=n).numpy()
                top1 = torch.bincount(decision.expert_indices[:, 0], minlength=n).numpy()
                direct_topk[name] = direct_topk.get(name, 0) + topk
                direct_top1[name] = direct_top1.get(name, 0) + top1
                s, b = decision.sequence_shape
                first = decision.expert_indices[:, 0].view(s, b)
                for j in range(b):
                    v = torch.bincount(first[:, j], minlength=n).float().numpy() / s
                    per_record.append((name, step * 3 + j, v))
    assert all(not moe._forward_hooks for moe in policy.moe_modules())  # hooks removed on exit
    records = recorder.records()
    # The VAE encoder does not run at inference, so it is not reported.
    assert records.layers == ["encoder.0", "encoder.1", "decoder.0", "decoder.1"]
    assert sorted(records.layers) == sorted(direct_topk)
    assert records.n_records == 12 and records.action.shape == (12, STATE_DIM)
    for name in records.layers:
        np.testing.assert_array_equal(records.aggregates[name].topk_counts, direct_topk[name])
        np.testing.assert_array_equal(records.aggregates[name].top1_counts, direct_top1[name])
        agg = records.aggregates[name]
        assert sum(agg.role_tokens.values()) == agg.n_tokens == direct_top1[name].sum()
        sample = records.hidden[name]
        assert sample.hidden.shape == (7, policy.config.dim_model)
        assert set(sample.record.tolist()) <= set(range(12))
    for name, record, v in per_record:
        np.testing.assert_allclose(records.top1_fraction[record, records.layer_index(name)], v, atol=1e-6)
    np.testing.assert_allclose(records.topk_fraction.sum(-1), 1, atol=1e-5)
    np.testing.assert_allclose(records.mean_prob.sum(-1), 1, atol=1e-5)


def test_recorder_respects_the_padding_mask_in_training_forwards():
    policy = tiny_policy()
    policy.train()
    g = torch.Generator().manual_seed(0)
    batch = observation_batch(2, seed=0) | {
        "action": torch.randn(2, 10, STATE_DIM, generator=g),
        "action_is_pad": torch.tensor([[False] * 6 + [True] * 4, [False] * 10]),
    }
    with RoutingRecorder(policy) as recorder:
        policy.forward(batch)
    records = recorder.records()
    assert "vae_encoder.0" in records.layers  # it runs when training
    for moe in policy.moe_modules():
        aggregate = records.aggregates[f"{moe.stack}.{moe.layer_index}"]
        np.testing.assert_array_equal(aggregate.topk_counts, moe.last_routing.tokens_per_expert.numpy())
        if moe.stack == "decoder":
            assert aggregate.n_tokens == 16  # 6 + 10 real chunk positions


def test_recorder_makes_records_only_when_the_model_runs_and_roles_follow_act():
    policy = tiny_policy(n_action_steps=5)
    policy.reset()
    made = []
    recorder = RoutingRecorder(policy)
    with recorder:
        for step in range(10):
            recorder.begin_step([StepContext(episode=0, step=step)])
            policy.select_action(observation_batch(1, seed=step))
            made.append(recorder.end_step())
    assert made == [True] + [False] * 4 + [True] + [False] * 4
    records = recorder.records()
    np.testing.assert_array_equal(records.step, [0, 5])
    assert records.action is None  # no action was given to end_step
    roles = token_roles("encoder", 5, policy.config)
    assert roles == [("latent", 0), ("state", 0), ("image", 0), ("image", 1), ("image", 2)]
    assert set(records.aggregates["encoder.0"].role_tokens) == {("latent", 0), ("state", 0), ("image", -1)}
    assert set(records.aggregates["decoder.1"].role_tokens) == {("action", s) for s in range(10)}


def test_recorder_removes_hooks_after_an_exception_and_checks_alignment():
    policy = tiny_policy()
    with pytest.raises(RuntimeError, match="boom"), RoutingRecorder(policy):
        raise RuntimeError("boom")
    assert all(not moe._forward_hooks for moe in policy.moe_modules())
    with RoutingRecorder(policy) as recorder:
        recorder.begin_step([StepContext(episode=0, step=0)])  # one context for a batch of two
        with pytest.raises(ValueError, match="contexts"):
            policy.predict_action_chunk(observation_batch(2, seed=0))


def test_reservoir_keeps_a_uniform_sample():
    capacity, n_items, trials = 20, 200, 400
    hits = np.zeros(n_items)
    for trial in range(trials):
        reservoir = _Reservoir(capacity, np.random.default_rng(trial))
        for start in range(0, n_items, 30):  # batches of 30, like tokens of a forward pass
            ids = np.arange(start, min(start + 30, n_items))
            reservoir.offer(len(ids), lambda chosen, ids=ids: {"id": ids[chosen]})
        kept = reservoir.sample()["id"]
        assert len(kept) == capacity and len(set(kept.tolist())) == capacity
        hits[kept] += 1
    rate = hits / trials  # every item should be kept with probability capacity / n_items = 0.1
    assert abs(rate[:100].mean() - 0.1) < 0.01 and abs(rate[100:].mean() - 0.1) < 0.01
