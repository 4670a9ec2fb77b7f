"""MEATConfig defaults, validation and LeRobot's plugin discovery."""

import dataclasses
import subprocess
import sys
import textwrap

import pytest
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig

from lerobot_meat import MEATConfig, MEATPolicy, parameter_counts


def test_defaults_follow_the_papers_table_11():
    cfg = MEATConfig()
    assert (cfg.dim_model, cfg.n_heads, cfg.dim_feedforward) == (512, 8, 3200)
    assert (cfg.n_encoder_layers, cfg.n_decoder_layers, cfg.n_vae_encoder_layers) == (4, 7, 4)
    assert (cfg.latent_dim, cfg.kl_weight, cfg.dropout, cfg.chunk_size) == (32, 10.0, 0.1, 100)
    assert (
        cfg.vision_backbone == "resnet18"
        and cfg.pretrained_backbone_weights == "ResNet18_Weights.IMAGENET1K_V1"
    )
    assert (cfg.n_experts, cfg.top_k, cfg.n_shared_experts) == (4, 2, 1)
    assert cfg.moe_layers == ["vae_encoder", "encoder", "decoder"]
    assert (cfg.load_balancing, cfg.router_aux_loss_coef, cfg.norm_type) == ("aux_loss", 1e-3, "layernorm")
    assert cfg.type == "meat"


@pytest.mark.parametrize(
    "overrides, field_name",
    [
        ({"top_k": 5}, "top_k"),
        ({"top_k": 0}, "top_k"),
        ({"n_experts": 0}, "n_experts"),
        ({"moe_layers": ["encoder", "middle"]}, "moe_layers"),
        ({"moe_layers": []}, "moe_layers"),
        ({"moe_layers": "encoder"}, "moe_layers"),
        ({"moe_layers": ["vae_encoder"], "use_vae": False}, "moe_layers"),
        ({"load_balancing": "switch"}, "load_balancing"),
        ({"norm_type": "batchnorm"}, "norm_type"),
        ({"router_aux_loss_coef": -1e-3}, "router_aux_loss_coef"),
        ({"aux_free_bias_update_rate": -0.1}, "aux_free_bias_update_rate"),
        ({"n_shared_experts": 2}, "n_shared_experts"),
        ({"collapse_warning_steps": 0}, "collapse_warning_steps"),
    ],
)
def test_bad_values_are_rejected_naming_the_field(overrides, field_name):
    with pytest.raises(ValueError, match=f"`{field_name}`"):
        MEATConfig(**overrides)


def test_paper_model_has_281m_parameters():
    features = dict(
        input_features={
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 480, 640)),
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
    )
    counts = parameter_counts(MEATPolicy(MEATConfig(pretrained_backbone_weights=None, **features)))
    assert abs(counts["total"] - 281e6) / 281e6 < 0.01, counts
    ffn = 512 * 3200 + 3200 + 3200 * 512 + 512
    assert counts["total"] - counts["active_per_token"] == 15 * 2 * ffn  # 2 of 4 experts skipped per token


def test_lerobot_discovers_the_plugin_in_a_fresh_interpreter():
    code = textwrap.dedent(
        """
        from lerobot.utils.import_utils import register_third_party_plugins
        from lerobot.policies.factory import get_policy_class, make_policy_config
        register_third_party_plugins()
        cfg = make_policy_config("meat", pretrained_backbone_weights=None)
        print(type(cfg).__module__, type(cfg).__name__, get_policy_class("meat").__name__)
        from lerobot.envs.configs import EnvConfig
        env_class = EnvConfig.get_choice_class("aloha_fast")
        print(env_class.__module__, env_class.__name__)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == [
        "lerobot_meat.configuration_meat", "MEATConfig", "MEATPolicy",
        "lerobot_meat.envs.configs", "AlohaFastEnvConfig",
    ]  # fmt: skip


def test_every_act_field_is_a_meat_field_with_acts_optimizer_preset():
    """What an ACT user sets works on MEAT: each ACTConfig field of the installed LeRobot line (0.7's
    `optimizer_fused` included), and the optimizer ACT builds from them."""
    act_fields = {f.name for f in dataclasses.fields(ACTConfig)}
    assert act_fields <= {f.name for f in dataclasses.fields(MEATConfig)}
    changed = {"optimizer_lr": 3e-4, "optimizer_weight_decay": 0.02}
    if "optimizer_fused" in act_fields:  # LeRobot 0.7's fused AdamW switch
        changed["optimizer_fused"] = False
    assert MEATConfig(**changed).get_optimizer_preset() == ACTConfig(**changed).get_optimizer_preset()
