"""MEAT under torch.compile, torch.export and bfloat16: the inference path traces into one graph with no host
read, the training forward breaks only where ACT's does, and the routing side (collapse monitor, aux-free
bias) still works from a compiled forward."""

import dataclasses
import logging

import pytest
import torch
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy

from helpers import GraphRecorder, tiny_config
from lerobot_meat import MEATPolicy
from test_policy import observation, training_batch


@pytest.fixture(autouse=True)
def fresh_dynamo():
    torch._dynamo.reset()
    yield
    torch._dynamo.reset()


def meat(**overrides) -> MEATPolicy:
    torch.manual_seed(0)
    return MEATPolicy(tiny_config(dropout=0.0, **overrides))


def test_inference_compiles_to_one_graph_without_host_reads_or_recompiles():
    policy = meat()
    policy.eval()
    recorder = GraphRecorder()
    compiled = torch.compile(policy.predict_action_chunk, fullgraph=True, backend=recorder)
    observations = [observation(seed) for seed in (1, 2, 3)]
    torch.testing.assert_close(compiled(observations[0]), policy.predict_action_chunk(observations[0]))
    with torch.compiler.set_stance("fail_on_recompile"):
        for obs in observations[1:]:
            torch.testing.assert_close(compiled(obs), policy.predict_action_chunk(obs))
    assert len(recorder.graphs) == 1
    assert recorder.host_reads() == []


class ActionChunk(torch.nn.Module):
    """(B, state) state and (B, 3, H, W) image -> (B, chunk, action): the policy's model call as a module."""

    def __init__(self, policy: MEATPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, state: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        return self.policy.predict_action_chunk({"observation.state": state, "observation.images.top": image})


def exported_host_reads(exported: torch.export.ExportedProgram) -> list[str]:
    """Host-read nodes anywhere in the program, nested graphs (e.g. the no_grad region) included."""
    return [
        str(node.target)
        for module in exported.graph_module.modules()
        if isinstance(module, torch.fx.GraphModule)
        for node in module.graph.nodes
        if "aten.item" in str(node.target) or "_local_scalar_dense" in str(node.target)
    ]


def test_inference_exports_and_matches_eager():
    obs, other = observation(), observation(seed=5)
    for dispatch in ("auto", "sorted"):
        policy = meat()
        policy.eval()
        for moe in policy.moe_modules():
            moe.dispatch = dispatch
        exported = torch.export.export(
            ActionChunk(policy), (obs["observation.state"], obs["observation.images.top"])
        )
        actions = exported.module()(other["observation.state"], other["observation.images.top"])
        torch.testing.assert_close(actions, policy.predict_action_chunk(other))
        if dispatch == "auto":
            assert exported_host_reads(exported) == []
        else:  # the sorted dispatch exports too, with its split sizes read on the host: the search finds them
            assert exported_host_reads(exported)


def act_like(config) -> ACTPolicy:
    fields = {field.name for field in dataclasses.fields(ACTConfig)}
    return ACTPolicy(ACTConfig(**{name: getattr(config, name) for name in fields if hasattr(config, name)}))


def test_training_forward_breaks_the_graph_only_where_act_does():
    """ACT's own breaks are the `.item()` of its loss dict; MEAT may not add any (each is a host read)."""
    batch = training_batch()
    explained = {}
    for name, policy in (("act", act_like(tiny_config(dropout=0.0))), ("meat", meat())):
        policy.train()
        torch._dynamo.reset()
        explained[name] = torch._dynamo.explain(policy.forward)(batch)
    act, meat_ = explained["act"], explained["meat"]
    assert len(act.break_reasons) > 0  # the comparison means something only if ACT does break

    def where(explanation) -> list[tuple[str, int]]:
        return [
            (reason.user_stack[-1].filename, reason.user_stack[-1].lineno)
            for reason in explanation.break_reasons
        ]

    assert where(meat_) == where(act)


def test_compiled_training_feeds_the_collapse_monitor_and_the_aux_free_update(caplog):
    policy = meat(
        top_k=1, load_balancing="aux_free", aux_free_bias_update_rate=0.01, collapse_warning_steps=2
    )
    for moe in policy.moe_modules():
        moe.expert_bias.copy_(torch.tensor([10.0, 0.0, 0.0, 0.0]))  # every token picks expert 0
    policy.train()
    compiled = torch.compile(policy.forward, backend="eager")
    with caplog.at_level(logging.WARNING):
        for seed in range(2):
            loss, info = compiled(training_batch(seed=seed))
            loss.backward()
            assert float(info["routing_effective_experts_min"]) == pytest.approx(1.0)
            policy.update()
    assert any("collapse" in record.getMessage().lower() for record in caplog.records)
    for moe in policy.moe_modules():
        # Expert 0 took every token, so its bias went down twice and the others' went up.
        torch.testing.assert_close(moe.expert_bias, torch.tensor([9.98, 0.02, 0.02, 0.02]))
        assert torch.count_nonzero(moe.load_since_update) == 0  # consumed by the update


def test_compiled_training_step_matches_eager():
    batch = training_batch()
    results = []
    for compile_it in (False, True):
        policy = meat()
        policy.train()
        forward = torch.compile(policy.forward, backend="eager") if compile_it else policy.forward
        torch.manual_seed(1)  # same VAE sample
        loss, info = forward(batch)
        loss.backward()
        grads = {name: p.grad.clone() for name, p in policy.named_parameters() if p.grad is not None}
        results.append((loss.detach(), float(info["router_aux_loss"]), grads))
    (eager_loss, eager_aux, eager_grads), (loss, aux, grads) = results
    torch.testing.assert_close(loss, eager_loss)
    assert aux == pytest.approx(eager_aux, rel=1e-6)
    assert grads.keys() == eager_grads.keys()
    for name, grad in grads.items():
        torch.testing.assert_close(grad, eager_grads[name], atol=1e-6, rtol=1e-5, msg=name)


def test_bfloat16_policy_keeps_routing_in_fp32_and_runs_under_autocast():
    policy = meat().to(torch.bfloat16)
    for moe in policy.moe_modules():
        assert moe.experts[0].linear1.weight.dtype == torch.bfloat16
        assert moe.router.weight.dtype == moe.expert_bias.dtype == torch.float32
    policy.train()
    batch = {
        key: value.to(torch.bfloat16) if value.is_floating_point() else value
        for key, value in training_batch().items()
    }
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, info = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss) and info["router_aux_loss"] > 0
    for moe in policy.moe_modules():
        assert moe.last_routing.router_probs.dtype == torch.float32
        assert moe.router.weight.grad is not None and torch.isfinite(moe.router.weight.grad).all()
    policy.eval()
    obs = {key: value.to(torch.bfloat16) for key, value in observation().items()}
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        actions = policy.predict_action_chunk(obs)
    assert actions.dtype == torch.bfloat16 and torch.isfinite(actions.float()).all()
