"""LoRA on MEAT through LeRobot's own PEFT path (`PreTrainedPolicy.wrap_with_peft`, what `lerobot-train
--peft.*` calls): the default targets, the frozen routing, every dispatch with adapters, the adapter round
trip. The `lerobot-train` / `lerobot-eval` run is in test_lerobot_cli.py. Needs the `peft` extra."""

import pytest
import torch

from helpers import tiny_config
from lerobot_meat import MEATPolicy
from test_policy import observation, training_batch


def lora_policy(tmp_path, **config):
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(dropout=0.0, **config))
    policy.save_pretrained(tmp_path / "base")
    policy.config.pretrained_path = str(tmp_path / "base")
    return policy, policy.wrap_with_peft(peft_cli_overrides={"method_type": "LORA", "r": 4})


def nudge_adapters(model) -> None:
    """LoRA's B starts at zero (the adapted policy is the base at first): move it, as training would."""
    with torch.no_grad():
        for name, param in model.named_parameters():
            if "lora_B" in name:
                param.add_(0.05)


def test_default_targets_adapt_every_expert_and_the_attention_and_freeze_the_routers(tmp_path):
    policy, model = lora_policy(tmp_path)
    trainable = [name for name, param in model.named_parameters() if param.requires_grad]
    assert trainable and all("lora_" in name for name in trainable)
    for moe_name, moe in ((n, m) for n, m in policy.named_modules() if m.__class__.__name__ == "SparseMoE"):
        for expert in range(moe.n_experts):
            for linear in ("linear1", "linear2"):
                assert any(f"{moe_name}.experts.{expert}.{linear}.lora_A" in n for n in trainable), moe_name
        assert any(f"{moe_name}.shared_expert.linear1.lora_A" in n for n in trainable)
        assert not moe.router.weight.requires_grad
    assert any(".self_attn.lora_A" in n for n in trainable)
    assert any(".multihead_attn.lora_A" in n for n in trainable)


def test_the_aux_free_bias_stays_the_base_checkpoints_under_peft(tmp_path):
    policy, model = lora_policy(tmp_path, load_balancing="aux_free", aux_free_bias_update_rate=0.1)
    model.train()
    for _ in range(3):
        model.forward(training_batch())[0].backward()
        model.update()  # what lerobot-train calls after each optimizer step
    assert all(torch.count_nonzero(moe.expert_bias) == 0 for moe in policy.moe_modules())
    plain = MEATPolicy(tiny_config(load_balancing="aux_free", aux_free_bias_update_rate=0.1))
    plain.train()
    plain.forward(training_batch())
    plain.update()
    assert any(torch.count_nonzero(moe.expert_bias) > 0 for moe in plain.moe_modules())  # the check can fail


def test_adapters_change_the_actions_in_every_dispatch_that_calls_the_experts(tmp_path):
    policy, model = lora_policy(tmp_path)
    nudge_adapters(model)
    model.eval()
    with torch.no_grad():
        adapted = model.predict_action_chunk(observation())
        with model.disable_adapter():
            base = model.predict_action_chunk(observation())
        assert (adapted - base).abs().max() > 1e-3
        for dispatch in ("sorted", "dense"):
            for moe in policy.moe_modules():
                moe.dispatch = dispatch
            actions = model.predict_action_chunk(observation())
            torch.testing.assert_close(actions, adapted, atol=1e-5, rtol=1e-5)
        for dispatch in ("padded", "grouped"):  # they read the weights: an adapter would be skipped silently
            for moe in policy.moe_modules():
                moe.dispatch = dispatch
            with pytest.raises(ValueError, match=f"dispatch '{dispatch}' reads the experts' weights"):
                model.predict_action_chunk(observation())


def test_a_saved_adapter_on_its_base_is_the_fine_tuned_policy(tmp_path):
    """What `lerobot-eval --policy.path=<adapter>` does: the base named by the adapter config, then the
    adapter."""
    from peft import PeftConfig, PeftModel

    _, model = lora_policy(tmp_path, load_balancing="aux_free")
    nudge_adapters(model)
    model.save_pretrained(tmp_path / "adapter")
    model.eval()
    with torch.no_grad():
        expected = model.predict_action_chunk(observation())
    adapter_config = PeftConfig.from_pretrained(tmp_path / "adapter")
    base = MEATPolicy.from_pretrained(adapter_config.base_model_name_or_path)
    loaded = PeftModel.from_pretrained(base, tmp_path / "adapter", config=adapter_config)
    loaded.eval()
    with torch.no_grad():
        torch.testing.assert_close(loaded.predict_action_chunk(observation()), expected)


def test_a_missing_peft_names_the_extra(monkeypatch, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "peft", None)  # `import peft` raises ImportError
    policy = MEATPolicy(tiny_config())
    policy.config.pretrained_path = str(tmp_path)
    with pytest.raises(ImportError, match=r"Install the `peft` extra"):
        policy.wrap_with_peft(peft_cli_overrides={"method_type": "LORA"})
