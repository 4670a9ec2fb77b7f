"""MEATPolicy: losses, routing outputs, norms, save/load, Hub pull from a cache and the pushed model card."""

import shutil
from pathlib import Path

import pytest
import torch
from lerobot.policies.act.modeling_act import ACTPolicy
from torch import nn

from helpers import IMAGE_SHAPE, STATE_DIM, tiny_config
from lerobot_meat import MEATPolicy, SparseMoE, make_meat_pre_post_processors, parameter_counts


def training_batch(batch_size=3, chunk=10, n_padded=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    action_is_pad = torch.zeros(batch_size, chunk, dtype=torch.bool)
    action_is_pad[0, chunk - n_padded :] = True
    return {
        "observation.images.top": torch.rand(batch_size, 3, IMAGE_SHAPE[0], IMAGE_SHAPE[1], generator=g),
        "observation.state": torch.randn(batch_size, STATE_DIM, generator=g),
        "action": torch.randn(batch_size, chunk, STATE_DIM, generator=g),
        "action_is_pad": action_is_pad,
    }


def observation(seed=1):
    batch = training_batch(batch_size=1, seed=seed)
    return {k: batch[k] for k in ("observation.images.top", "observation.state")}


def test_eval_mode_loss_is_acts_loss_and_only_reports_the_balancing_loss():
    """lerobot-train's held-out eval_loss calls forward in eval mode: MEAT's must follow ACT's rule (the
    reconstruction loss alone), so the two policies' eval losses compare. Without a VAE, ACT's forward also
    runs in eval mode on LeRobot 0.4."""
    batch = training_batch()
    torch.manual_seed(0)
    meat = MEATPolicy(
        tiny_config(use_vae=False, moe_layers=["encoder", "decoder"], router_aux_loss_coef=0.5, dropout=0.0)
    )
    act = ACTPolicy(meat.config)
    # ACT's weights everywhere but in the MoE slots: the same backbone, attention and heads.
    act.load_state_dict(meat.state_dict(), strict=False)
    meat.eval()
    act.eval()
    with torch.no_grad():
        meat_loss, meat_info = meat.forward(batch)
    assert meat_info["router_aux_loss"] > 0  # still reported
    assert meat_loss.item() == pytest.approx(meat_info["l1_loss"], rel=1e-6)
    with torch.no_grad():
        act_loss, act_info = act.forward(batch)
    assert act_loss.item() == pytest.approx(act_info["l1_loss"], rel=1e-6)

    meat.train()
    train_loss, train_info = meat.forward(batch)
    assert train_loss.item() == pytest.approx(
        train_info["l1_loss"] + 0.5 * train_info["router_aux_loss"], rel=1e-5
    )


def test_moe_replaces_the_ffn_of_every_requested_stack():
    policy = MEATPolicy(
        tiny_config(n_encoder_layers=2, n_decoder_layers=3, moe_layers=["encoder", "decoder"])
    )
    stacks = [(moe.stack, moe.layer_index) for moe in policy.moe_modules()]
    assert stacks == [("encoder", 0), ("encoder", 1), ("decoder", 0), ("decoder", 1), ("decoder", 2)]
    assert not any(isinstance(m, SparseMoE) for m in policy.model.vae_encoder.modules())


def test_forward_adds_the_weighted_aux_loss_and_routing_health():
    batch = training_batch()
    losses = {}
    for mode in ("aux_loss", "none"):
        torch.manual_seed(0)
        policy = MEATPolicy(tiny_config(load_balancing=mode, router_aux_loss_coef=0.5, dropout=0.0))
        policy.train()
        torch.manual_seed(1)  # same VAE sample in both runs
        losses[mode] = policy.forward(batch)
    (loss_aux, info_aux), (loss_none, info_none) = losses["aux_loss"], losses["none"]
    assert info_aux["router_aux_loss"] == pytest.approx(info_none["router_aux_loss"], rel=1e-5)
    assert loss_aux.item() == pytest.approx(loss_none.item() + 0.5 * info_aux["router_aux_loss"], rel=1e-5)
    assert {
        "l1_loss",
        "kld_loss",
        "routing_entropy_mean",
        "routing_entropy_min",
        "routing_effective_experts_min",
    } <= set(info_aux)
    assert 0 <= info_aux["routing_entropy_min"] <= info_aux["routing_entropy_mean"] <= 1
    assert 1 <= info_aux["routing_effective_experts_min"] <= 4


def test_padded_actions_are_excluded_from_vae_encoder_and_decoder_routing():
    policy = MEATPolicy(tiny_config())
    policy.train()
    batch = training_batch(n_padded=4)
    policy.forward(batch)
    for moe in policy.moe_modules():
        decision = moe.last_routing
        seq_len, batch_size = decision.sequence_shape
        if moe.stack == "encoder":
            assert decision.token_mask is None
            continue
        mask = decision.token_mask.view(seq_len, batch_size)
        assert mask[-10:].T.tolist() == (~batch["action_is_pad"]).tolist()
        assert mask[:-10].all()  # cls / robot-state tokens of the VAE encoder are real
        assert moe.trailing_pad_mask is None  # cleared after the forward


def test_update_moves_the_bias_only_for_aux_free():
    for mode, should_move in (("aux_free", True), ("aux_loss", False)):
        policy = MEATPolicy(tiny_config(load_balancing=mode, aux_free_bias_update_rate=0.01))
        policy.train()
        policy.forward(training_batch())
        policy.update()
        moved = any(torch.count_nonzero(moe.expert_bias) for moe in policy.moe_modules())
        assert moved == should_move, mode


def test_rmsnorm_switches_every_transformer_norm():
    layer_norm_policy = MEATPolicy(tiny_config())
    n_norms = sum(isinstance(m, nn.LayerNorm) for m in layer_norm_policy.modules())
    policy = MEATPolicy(tiny_config(norm_type="rmsnorm"))
    assert not any(isinstance(m, nn.LayerNorm) for m in policy.modules())
    assert sum(isinstance(m, nn.RMSNorm) for m in policy.modules()) == n_norms > 0
    policy.eval()
    assert policy.predict_action_chunk(observation()).shape == (1, 10, STATE_DIM)


def test_meat_processors_are_acts():
    cfg = tiny_config()
    pre, post = make_meat_pre_post_processors(cfg, dataset_stats=None)
    assert [type(step).__name__ for step in pre.steps] == [
        "RenameObservationsProcessorStep",
        "AddBatchDimensionProcessorStep",
        "DeviceProcessorStep",
        "NormalizerProcessorStep",
    ]
    assert [type(step).__name__ for step in post.steps] == [
        "UnnormalizerProcessorStep",
        "DeviceProcessorStep",
    ]


def trained_a_little(load_balancing="aux_free") -> MEATPolicy:
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(load_balancing=load_balancing, aux_free_bias_update_rate=0.05))
    policy.train()
    for seed in range(3):
        policy.forward(training_batch(seed=seed))
        policy.update()
    policy.eval()
    return policy


def test_save_and_load_give_identical_actions_and_bias(tmp_path):
    policy = trained_a_little()
    policy.save_pretrained(tmp_path)
    loaded = MEATPolicy.from_pretrained(tmp_path)
    assert isinstance(loaded, MEATPolicy)
    for saved, restored in zip(policy.moe_modules(), loaded.moe_modules(), strict=True):
        assert torch.count_nonzero(saved.expert_bias) > 0
        torch.testing.assert_close(saved.expert_bias, restored.expert_bias)
    obs = observation()
    torch.testing.assert_close(policy.predict_action_chunk(obs), loaded.predict_action_chunk(obs))


def write_hub_cache(cache: Path, repo_id: str, files_dir: Path) -> None:
    """Lay out files as huggingface_hub leaves a downloaded snapshot."""
    commit = "0123456789abcdef0123456789abcdef01234567"
    repo_dir = cache / f"models--{repo_id.replace('/', '--')}"
    (repo_dir / "refs").mkdir(parents=True)
    (repo_dir / "refs" / "main").write_text(commit)
    shutil.copytree(files_dir, repo_dir / "snapshots" / commit)


def test_pull_by_repo_id_from_an_offline_hub_cache(tmp_path, monkeypatch):
    policy = trained_a_little()
    saved = tmp_path / "saved"
    policy.save_pretrained(saved)
    pre, post = make_meat_pre_post_processors(policy.config, dataset_stats=None)
    pre.save_pretrained(saved)
    post.save_pretrained(saved)
    cache = tmp_path / "hub"
    write_hub_cache(cache, "someone/meat-tiny", saved)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr("huggingface_hub.constants.HF_HUB_OFFLINE", True)
    monkeypatch.setattr("huggingface_hub.constants.HF_HUB_CACHE", str(cache))

    from lerobot.policies.factory import make_pre_post_processors

    pulled = MEATPolicy.from_pretrained("someone/meat-tiny", cache_dir=cache)
    obs = observation()
    torch.testing.assert_close(pulled.predict_action_chunk(obs), policy.predict_action_chunk(obs))
    pulled_pre, _ = make_pre_post_processors(pulled.config, pretrained_path="someone/meat-tiny")
    assert "NormalizerProcessorStep" in [type(step).__name__ for step in pulled_pre.steps]
    with pytest.raises(Exception):  # noqa: B017 - a repo that is not cached cannot be pulled offline
        MEATPolicy.from_pretrained("someone/not-cached", cache_dir=cache)


def lerobot_publishing_module():
    """LeRobot 0.7's `lerobot.common.train_utils` (it publishes trained policies), None before 0.7."""
    try:
        from lerobot.common import train_utils
    except ImportError:
        return None
    return train_utils if hasattr(train_utils, "publish_trained_model") else None


def publish_as_lerobot_train_does(train_cfg, policy, preprocessor, postprocessor) -> None:
    """What the installed `lerobot-train` runs to publish: 0.7's `publish_trained_model` (weights, processors,
    then the card in a commit of its own), or 0.4's `push_model_to_hub` and the processors' own pushes."""
    publish_trained_model = lerobot_publishing_module() and lerobot_publishing_module().publish_trained_model
    if publish_trained_model:
        publish_trained_model(train_cfg, policy, preprocessor, postprocessor, dataset_meta=None)
    else:
        policy.push_model_to_hub(train_cfg)
        preprocessor.push_to_hub(train_cfg.policy.repo_id)
        postprocessor.push_to_hub(train_cfg.policy.repo_id)


def test_publishing_pushes_weights_config_processors_and_meats_card(monkeypatch):
    """Everything up to the network runs for real: HfApi's repo creation and uploads are stubbed (each upload
    is recorded into a fake repo, later commits overwriting earlier files), and card validation, which asks
    the Hub."""
    from types import SimpleNamespace

    from huggingface_hub import HfApi, ModelCard
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    policy = trained_a_little(load_balancing="aux_loss")
    policy.config.repo_id = "someone/meat-tiny"
    preprocessor, postprocessor = make_meat_pre_post_processors(policy.config, dataset_stats=None)
    repos: dict[str, dict[str, bytes]] = {}
    commits: list[str] = []

    def fake_upload_folder(self, *, repo_id, folder_path, **kwargs):
        files = {str(p.relative_to(folder_path)): p.read_bytes() for p in Path(folder_path).rglob("*")}
        repos.setdefault(repo_id, {}).update({name: data for name, data in files.items() if data or name})
        commits.append(repo_id)
        return SimpleNamespace(repo_url=SimpleNamespace(url=f"https://hub/{repo_id}"), oid="0" * 40)

    def fake_create_repo(self, repo_id, **kwargs):
        return SimpleNamespace(repo_id=repo_id, url=f"https://hub/{repo_id}")

    monkeypatch.setattr(HfApi, "create_repo", fake_create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", fake_upload_folder)
    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **kw: None)
    train_cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="someone/aloha_scripted"), policy=policy.config, steps=123
    )
    publish_as_lerobot_train_does(train_cfg, policy, preprocessor, postprocessor)

    assert set(repos) == {"someone/meat-tiny"} and len(commits) >= 3, commits
    repo = repos["someone/meat-tiny"]
    for name in ("model.safetensors", "config.json", "train_config.json", "README.md",
                 "policy_preprocessor.json", "policy_postprocessor.json"):  # fmt: skip
        assert name in repo, sorted(repo)
    card = repo["README.md"].decode()
    assert_lerobot_card_with_meat_section(card)
    for text in (
        "Mixture-of-Experts Action Chunking Transformer",
        "top-2 of 4",
        "aux_loss",
        "10.1016/j.robot.2026.105616",
        "someone/aloha_scripted",
        "vae_encoder, encoder, decoder",
    ):
        assert text in card, text
    assert "lerobot_policy_meat" in card and "meat" in card.split("---")[1]  # tags in the YAML header
    from safetensors.torch import load

    weights = load(repo["model.safetensors"])
    torch.testing.assert_close(weights["model.action_head.weight"], policy.model.action_head.weight)


def assert_lerobot_card_with_meat_section(card: str) -> None:
    """LeRobot's own sections first, as LeRobot renders them for the installed line, then MEAT's."""
    lerobot_sections = ("# Model Card for meat", "## How to Get Started with the Model", "## Model Details")
    for heading in lerobot_sections:
        assert heading in card, heading
    meat_heading = "## MEAT: Mixture-of-Experts Action Chunking Transformer"
    assert card.count(meat_heading) == 1
    assert card.index(meat_heading) > max(card.index(heading) for heading in lerobot_sections)
    assert "Model type not recognized" not in card
    header = card.split("---")[1]
    for tag in ("lerobot", "robotics", "meat", "mixture-of-experts"):
        assert f"- {tag}" in header, tag


@pytest.fixture
def card_validation_offline(monkeypatch):
    """`ModelCard.validate` asks the Hub (a network boundary): stubbed."""
    from huggingface_hub import ModelCard

    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **kw: None)


def test_the_card_states_training_steps_when_the_train_config_is_known(card_validation_offline):
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    policy = MEATPolicy(tiny_config())
    train_cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="someone/aloha_scripted"), policy=policy.config, steps=123
    )
    card = policy.generate_model_card("someone/aloha_scripted", "meat", None, None, cfg=train_cfg)
    assert "Trained for 123 steps at batch size 8 on `someone/aloha_scripted`" in str(card)
    assert_lerobot_card_with_meat_section(str(card))
    without_cfg = policy.generate_model_card("someone/aloha_scripted", "meat", None, None)
    assert "Trained with LeRobot." in str(without_cfg)


def test_parameter_counts_of_a_config_equal_those_of_its_built_policy():
    from lerobot_meat.model_card import parameter_counts_of

    config = tiny_config(n_experts=3, top_k=1)
    assert parameter_counts_of(config, MEATPolicy) == parameter_counts(MEATPolicy(config))


def test_lerobots_card_renderer_is_wrapped_once_and_leaves_other_policies_alone(card_validation_offline):
    """LeRobot 0.7's free card function renders MEAT's card for MEAT and its own for ACT; 0.4 has none."""
    from lerobot_meat.model_card import install_meat_model_card

    train_utils = lerobot_publishing_module()
    if train_utils is None:
        install_meat_model_card(MEATPolicy)  # nothing to wrap: must not fail
        return
    install_meat_model_card(MEATPolicy)
    wrapped = train_utils.generate_model_card
    install_meat_model_card(MEATPolicy)
    assert train_utils.generate_model_card is wrapped and wrapped.renders_meat_cards
    from lerobot.policies.act.configuration_act import ACTConfig

    act_card = str(wrapped(ACTConfig()))
    assert "Action Chunking with Transformers" in act_card and "Mixture-of-Experts" not in act_card
    assert_lerobot_card_with_meat_section(str(wrapped(tiny_config())))


def test_chunk_serving_refuses_temporal_ensembling_and_describes_plain_chunks():
    """LeRobot 0.7 serves chunks (background and remote inference) from `chunk_inference_spec`: MEAT's is
    ACT's, so temporal ensembling, which needs a policy call every tick, is refused there by name."""
    ensembling = MEATPolicy(tiny_config(temporal_ensemble_coeff=0.01, n_action_steps=1))
    ensembling.eval()
    assert ensembling.select_action(observation()).shape == (1, STATE_DIM)  # per-tick inference still works
    if not hasattr(ensembling, "chunk_inference_spec"):  # LeRobot 0.4 serves no chunks
        return
    with pytest.raises(ValueError, match="Chunk inference does not support temporal ensembling"):
        ensembling.chunk_inference_spec()
    spec = MEATPolicy(tiny_config(n_action_steps=6)).chunk_inference_spec()
    assert (spec.prediction_steps, spec.execution_steps) == (10, 6)


def test_is_still_an_act_policy():
    assert issubclass(MEATPolicy, ACTPolicy)


def test_training_warns_when_a_layer_collapses_onto_one_expert(caplog):
    policy = MEATPolicy(tiny_config(top_k=1, load_balancing="none", collapse_warning_steps=2))
    for moe in policy.moe_modules():
        moe.expert_bias.copy_(torch.tensor([10.0, 0.0, 0.0, 0.0]))  # every token picks expert 0
    policy.train()
    with caplog.at_level("WARNING"):
        _, info = policy.forward(training_batch())
        assert info["routing_effective_experts_min"] == pytest.approx(1.0)
        assert not [r for r in caplog.records if "collapse" in r.getMessage().lower()]
        policy.forward(training_batch(seed=1))
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("decoder.0" in message for message in warnings), warnings


def test_runs_under_mixed_precision_like_lerobot_amp():
    """--policy.use_amp=true: lerobot-eval runs inference under torch.autocast, lerobot-train too."""
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(dropout=0.0))
    policy.eval()
    with torch.no_grad():
        full_precision = policy.predict_action_chunk(observation())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mixed = policy.predict_action_chunk(observation())
    # ACT's action head is a Linear, so under autocast the chunk comes out in bfloat16, as ACTPolicy's does.
    assert mixed.dtype == torch.bfloat16
    torch.testing.assert_close(mixed.float(), full_precision, atol=0.05, rtol=0.05)  # max diff 0.013 here

    policy.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = policy.forward(training_batch())
    loss.backward()
    assert torch.isfinite(loss)
    for moe in policy.moe_modules():  # the VAE encoder's layers included
        assert moe.router.weight.grad is not None and torch.isfinite(moe.router.weight.grad).all()

    # Without the VAE, whose latent sample draws other random numbers in bfloat16, the two losses compare.
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(dropout=0.0, use_vae=False, moe_layers=["encoder", "decoder"]))
    policy.train()
    _, full_precision_info = policy.forward(training_batch())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        _, mixed_info = policy.forward(training_batch())
    for key in ("l1_loss", "router_aux_loss"):
        assert mixed_info[key] == pytest.approx(full_precision_info[key], rel=0.01), key  # 0.07% here
