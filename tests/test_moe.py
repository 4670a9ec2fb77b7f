"""The MoE layer's math against naive per-token references and hand computations."""

import pytest
import torch
import torch.nn.functional as F

from helpers import GraphRecorder
from lerobot_meat.moe import DISPATCHES, FeedForward, RoutingDecision, SparseMoE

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


def run_layer(moe: SparseMoE, x: torch.Tensor, upstream: torch.Tensor) -> dict[str, torch.Tensor]:
    """Everything a training step takes from the layer: output, gradients, balancing loss and load."""
    x = x.detach().clone().requires_grad_(True)
    moe.zero_grad(set_to_none=True)
    out = moe(x)
    aux = moe.last_routing.load_balancing_loss()
    ((out * upstream).sum() + aux).backward()
    results = {
        "out": out.detach(),
        "x.grad": x.grad,
        "aux": aux.detach(),
        "load": moe.load_since_update.clone(),
    }
    results.update({f"{name}.grad": p.grad for name, p in moe.named_parameters()})
    return results


@pytest.mark.parametrize("top_k,shared", [(2, True), (1, False), (3, True)])
def test_every_dispatch_gives_the_same_outputs_gradients_and_statistics(top_k, shared):
    moe = make_moe(top_k, shared)
    moe.expert_bias.copy_(torch.tensor([0.0, 0.4, -0.3, 0.0]))
    moe.train()
    moe.trailing_pad_mask = torch.tensor([[False, True], [False, False], [True, True]])  # (B=3, P=2)
    x, upstream = torch.randn(7, 3, D), torch.randn(7, 3, D)
    moe.dispatch = "sorted"
    reference = run_layer(moe, x, upstream)
    assert torch.count_nonzero(reference["load"]) > 0
    for dispatch in DISPATCHES:
        moe.dispatch = dispatch
        got = run_layer(moe, x, upstream)
        assert got.keys() == reference.keys()
        for key, expected in reference.items():
            assert got[key] is not None, (dispatch, key)
            torch.testing.assert_close(got[key], expected, atol=1e-5, rtol=1e-5, msg=f"{dispatch}: {key}")


def test_auto_dispatch_sorts_in_eager_cpu_only():
    moe = make_moe()
    assert moe.resolved_dispatch(torch.zeros(3, D)) == "sorted"
    assert moe.resolved_dispatch(torch.zeros(3, D, device="meta")) == "dense"
    moe.dispatch = "padded"
    assert moe.resolved_dispatch(torch.zeros(3, D)) == "padded"
    moe.dispatch = "unknown"
    with pytest.raises(ValueError, match="dispatch"):
        moe(torch.zeros(2, 1, D))


@pytest.mark.parametrize("dispatch", ["dense", "padded"])
def test_static_dispatches_need_no_host_read(dispatch):
    """Meta tensors have shapes but no data: any read of the counts by the host raises on them."""
    moe = make_moe().to("meta")
    moe.train()
    moe.dispatch = dispatch
    out = moe(torch.empty(5, 2, D, device="meta"))
    assert out.shape == (5, 2, D)
    moe.dispatch = "sorted"
    with pytest.raises(Exception):  # noqa: B017 - the sorted dispatch reads the split sizes
        moe(torch.empty(5, 2, D, device="meta"))


# Not "grouped": torch's shape function for the traced grouped matmul accepts bfloat16 only (torch 2.10).
@pytest.mark.parametrize("dispatch", ["dense", "padded", "sorted"])
def test_static_dispatches_compile_to_one_graph_without_host_reads_or_recompiles(dispatch):
    """torch 2.10 traces the sorted dispatch into one graph too, with `.item()` nodes (unbacked split sizes):
    the host still reads the counts, so the graphs themselves are searched for host reads."""
    torch._dynamo.reset()
    moe = make_moe()
    moe.train()
    moe.dispatch = dispatch
    recorder = GraphRecorder()
    compiled = torch.compile(moe, fullgraph=True, backend=recorder)
    inputs = [torch.randn(5, 2, D, generator=torch.Generator().manual_seed(seed)) for seed in range(3)]
    torch.testing.assert_close(compiled(inputs[0]), moe(inputs[0]))
    with torch.compiler.set_stance("fail_on_recompile"):
        for x in inputs[1:]:  # other routings, same shapes
            torch.testing.assert_close(compiled(x), moe(x))
    assert len(recorder.graphs) == 1
    if dispatch == "sorted":
        assert recorder.host_reads()
    else:
        assert recorder.host_reads() == []


@pytest.mark.parametrize("dispatch", DISPATCHES)
def test_expert_without_tokens_still_gets_a_zero_gradient(dispatch):
    """DDP without find_unused_parameters needs a gradient for every parameter at every step."""
    moe = make_moe()
    moe.dispatch = dispatch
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


def test_routing_stays_fp32_when_the_layer_is_cast_to_bfloat16():
    moe = make_moe().to(torch.bfloat16)
    assert moe.experts[0].linear1.weight.dtype == torch.bfloat16
    assert moe.router.weight.dtype == moe.expert_bias.dtype == moe.load_since_update.dtype == torch.float32
    moe.train()
    out = moe(torch.randn(4, 2, D, dtype=torch.bfloat16))
    assert out.dtype == torch.bfloat16
    assert moe.last_routing.router_probs.dtype == torch.float32
    moe.update_expert_bias(1e-3)
    # A step this small next to a bias of order 1 is lost in bfloat16 (spacing 2^-7 there).
    moe.expert_bias.add_(1.0)
    moe(torch.randn(4, 2, D, dtype=torch.bfloat16))
    before = moe.expert_bias.clone()
    moe.update_expert_bias(1e-3)
    assert torch.count_nonzero(moe.expert_bias - before) > 0
