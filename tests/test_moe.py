"""The MoE layer's math against naive per-token references and hand computations."""

import pytest
import torch
import torch.nn.functional as F

from lerobot_meat.moe import FeedForward, RoutingDecision, SparseMoE

D, FF, N = 8, 16, 4


def make_moe(top_k=2, shared=True, seed=0) -> SparseMoE:
    torch.manual_seed(seed)
    experts = [FeedForward.new(D, FF, dropout=0.0, activation=F.relu) for _ in range(N)]
    shared_expert = FeedForward.new(D, FF, dropout=0.0, activation=F.relu) if shared else None
    return SparseMoE(experts, D, top_k, shared_expert, stack="encoder", layer_index=0)


def naive_moe(moe: SparseMoE, x: torch.Tensor) -> torch.Tensor:
    """Token by token, expert by expert, straight from the paper's equations."""
    outputs = []
    for token in x.reshape(-1, D):
        probs = torch.softmax(moe.router.weight @ token, dim=-1)
        order = sorted(range(N), key=lambda n: float(probs[n].detach() + moe.expert_bias[n]), reverse=True)
        chosen = order[: moe.top_k]
        total = sum(probs[n] for n in chosen)
        y = sum(probs[n] / total * moe.experts[n](token) for n in chosen)
        if moe.shared_expert is not None:
            y = y + moe.shared_expert(token)
        outputs.append(y)
    return torch.stack(outputs).view_as(x)


@pytest.mark.parametrize("top_k,shared", [(2, True), (2, False), (1, True), (4, False)])
def test_layer_matches_naive_reference_outputs_and_gradients(top_k, shared):
    moe = make_moe(top_k, shared)
    moe.expert_bias.copy_(torch.tensor([0.0, 0.3, -0.2, 0.1]))  # the bias must change the choice only
    x = torch.randn(5, 3, D, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_(True)
    upstream = torch.randn(5, 3, D)

    out = moe(x)
    (out * upstream).sum().backward()
    grads = {name: p.grad.clone() for name, p in moe.named_parameters()}
    moe.zero_grad()
    ref = naive_moe(moe, x_ref)
    (ref * upstream).sum().backward()

    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(x.grad, x_ref.grad, atol=1e-5, rtol=1e-5)
    for name, p in moe.named_parameters():
        ref_grad = torch.zeros_like(p) if p.grad is None else p.grad  # the reference skips unchosen experts
        torch.testing.assert_close(grads[name], ref_grad, atol=1e-5, rtol=1e-5, msg=name)


def test_routing_decision_describes_the_forward_pass():
    moe = make_moe()
    x = torch.randn(4, 2, D)
    moe(x)
    decision = moe.last_routing
    assert (decision.stack, decision.layer_index, decision.sequence_shape) == ("encoder", 0, (4, 2))
    assert decision.router_probs.shape == (8, N) and decision.expert_indices.shape == (8, 2)
    # No copy of the (T, D) input is kept: a recorder's forward hook receives the input itself.
    assert not any(v.shape == (8, D) for v in vars(decision).values() if isinstance(v, torch.Tensor))
    torch.testing.assert_close(decision.gate_weights.sum(-1), torch.ones(8))
    expected_probs = torch.softmax(x.reshape(8, D) @ moe.router.weight.T, dim=-1)
    torch.testing.assert_close(decision.router_probs, expected_probs)
    assert int(decision.tokens_per_expert.sum()) == 8 * 2


def test_expert_without_tokens_still_gets_a_zero_gradient():
    """DDP without find_unused_parameters needs a gradient for every parameter at every step."""
    moe = make_moe()
    moe.expert_bias.copy_(torch.tensor([0.0, 0.0, 0.0, -1e4]))  # expert 3 can never be chosen
    moe(torch.randn(6, 2, D)).sum().backward()
    assert int(moe.last_routing.tokens_per_expert[3]) == 0
    for p in moe.experts[3].parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) == 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in moe.experts[0].parameters())


def decision_from(probs: torch.Tensor, top_k: int, token_mask=None) -> RoutingDecision:
    indices = probs.topk(top_k, dim=-1).indices
    gates = probs.gather(-1, indices)
    return RoutingDecision(
        "decoder",
        0,
        (probs.shape[0], 1),
        probs,
        indices,
        gates / gates.sum(-1, keepdim=True),
        token_mask,
    )


def test_load_balancing_loss_matches_hand_computation():
    probs = torch.tensor([[0.5, 0.3, 0.1, 0.1], [0.4, 0.1, 0.4, 0.1], [0.1, 0.2, 0.3, 0.4]])
    # top-2: token0 {0,1}, token1 {0,2} (ties broken by topk; 0.4 vs 0.4 both chosen), token2 {3,2}
    f = torch.tensor([2, 1, 2, 1]) / 3
    p = probs.mean(0)
    expected = 4 * float((f * p).sum())
    assert decision_from(probs, 2).load_balancing_loss().item() == pytest.approx(expected)


def test_uniform_router_gives_top_k_and_skewed_routers_more():
    uniform = torch.full((12, N), 1 / N)
    assert decision_from(uniform, 2).load_balancing_loss().item() == pytest.approx(2.0)
    torch.manual_seed(0)
    for _ in range(20):
        skewed = torch.softmax(torch.randn(12, N) * 3 + torch.tensor([2.0, 0, 0, 0]), dim=-1)
        assert decision_from(skewed, 2).load_balancing_loss().item() > 2.0


def test_padded_tokens_do_not_count():
    probs = torch.tensor([[0.7, 0.1, 0.1, 0.1], [0.1, 0.1, 0.1, 0.7], [0.1, 0.7, 0.1, 0.1]])
    mask = torch.tensor([True, True, False])
    masked = decision_from(probs, 1, mask)
    only_real = decision_from(probs[:2], 1)
    assert masked.load_balancing_loss().item() == pytest.approx(only_real.load_balancing_loss().item())
    torch.testing.assert_close(masked.tokens_per_expert, torch.tensor([1.0, 0.0, 0.0, 1.0]))


@pytest.mark.parametrize("masked", [False, True])
def test_routing_statistics_need_no_host_sync(masked):
    """Boolean indexing, bincount or .item() would make each MoE layer of a training step wait for the GPU.

    Meta tensors have shapes but no data, so any such data-dependent op raises on them.
    """
    tokens, top_k = 6, 2
    probs = torch.empty(tokens, N, device="meta")
    mask = torch.empty(tokens, dtype=torch.bool, device="meta") if masked else None
    decision = RoutingDecision(
        "decoder",
        0,
        (tokens, 1),
        probs,
        torch.empty(tokens, top_k, dtype=torch.long, device="meta"),
        torch.empty(tokens, top_k, device="meta"),
        mask,
    )
    assert decision.tokens_per_expert.shape == (N,)
    assert decision.load_balancing_loss().shape == ()


def test_trailing_pad_mask_marks_the_last_tokens_of_each_sequence():
    moe = make_moe(top_k=1)
    moe.trailing_pad_mask = torch.tensor([[False, True], [False, False]])  # (B=2, P=2), batch 0 pads last
    moe(torch.randn(3, 2, D))  # S=3: one prefix token + two action tokens
    mask = moe.last_routing.token_mask.view(3, 2)
    assert mask.tolist() == [[True, True], [True, True], [False, True]]


def test_aux_free_bias_balances_a_skewed_router_without_touching_gates():
    torch.manual_seed(0)
    moe = make_moe(top_k=1, shared=False)
    with torch.no_grad():
        moe.router.weight.normal_(0, 0.1)
        moe.router.weight[0] += 0.3  # inputs are positive, so expert 0 wins nearly every token
    x = torch.randn(64, 4, D).abs()
    moe.train()
    moe(x)
    probs_before = moe.last_routing.router_probs.detach().clone()
    initial_share = moe.last_routing.tokens_per_expert / x.shape[0] / x.shape[1]
    assert initial_share[0] > 0.9

    recent_loads = []
    for step in range(400):
        moe(x)
        if step >= 300:
            recent_loads.append(moe.last_routing.tokens_per_expert)
        moe.update_expert_bias(rate=1e-3)
    share = torch.stack(recent_loads).mean(0) / x.shape[0] / x.shape[1]
    assert share.max() < 0.35, f"still skewed: {share.tolist()}"
    # The bias changed which experts are picked but not the probabilities the gates are made from.
    moe(x)
    torch.testing.assert_close(moe.last_routing.router_probs, probs_before)
    chosen = moe.last_routing.expert_indices[:, 0]
    assert (chosen != 0).float().mean() > 0.5  # most tokens now leave expert 0
    torch.testing.assert_close(moe.last_routing.gate_weights, torch.ones(x.shape[0] * x.shape[1], 1))


def test_bias_never_changes_in_eval_mode():
    moe = make_moe()
    moe.eval()
    moe(torch.randn(4, 2, D))
    moe.update_expert_bias(rate=0.1)
    assert torch.count_nonzero(moe.expert_bias) == 0
