"""A broken checkpoint is one exception naming its weights file and what is wrong, on the path that
`lerobot-eval` and the lab's commands load through."""

import json
from pathlib import Path

import pytest

from helpers import tiny_config
from lerobot_meat import CheckpointError, MEATPolicy


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("meat") / "pretrained_model"
    MEATPolicy(tiny_config(n_experts=4, moe_layers=["encoder", "decoder"])).save_pretrained(path)
    return path


def copy_with(saved: Path, target: Path, **config_changes) -> Path:
    target.mkdir()
    (target / "model.safetensors").write_bytes((saved / "model.safetensors").read_bytes())
    config = json.loads((saved / "config.json").read_text())
    (target / "config.json").write_text(json.dumps({**config, **config_changes}))
    return target


def test_a_sound_checkpoint_loads(saved):
    assert MEATPolicy.from_pretrained(saved).config.n_experts == 4


@pytest.mark.parametrize("kept", [0.5, 0.0001], ids=["half", "header-only"])
def test_a_truncated_weights_file_is_one_error_naming_it(saved, tmp_path, kept):
    broken = copy_with(saved, tmp_path / "broken")
    data = (broken / "model.safetensors").read_bytes()
    (broken / "model.safetensors").write_bytes(data[: max(1, int(len(data) * kept))])
    with pytest.raises(CheckpointError, match="cannot be read as safetensors weights") as error:
        MEATPolicy.from_pretrained(broken)
    assert str(error.value).startswith(f"{broken / 'model.safetensors'} ") and "truncated" in str(error.value)


def test_weights_of_another_expert_count_name_both_counts(saved, tmp_path):
    edited = copy_with(saved, tmp_path / "six", n_experts=6)
    message = f"{edited / 'model.safetensors'} does not match its config: config.json says n_experts=6, the "
    with pytest.raises(CheckpointError, match="the weights hold 4 experts per MoE layer") as error:
        MEATPolicy.from_pretrained(edited)
    assert str(error.value).startswith(message)


def test_weights_of_other_layers_are_refused_rather_than_loaded_with_random_routers(saved, tmp_path):
    edited = copy_with(saved, tmp_path / "vae", moe_layers=["vae_encoder", "encoder", "decoder"])
    with pytest.raises(CheckpointError, match=r"its layers differ.*the config needs model\.vae_encoder"):
        MEATPolicy.from_pretrained(edited)
    edited = copy_with(saved, tmp_path / "wide", dim_feedforward=2 * tiny_config().dim_feedforward)
    with pytest.raises(CheckpointError, match=r"linear1.weight is \[\d+, \d+\] in the file, \[\d+, \d+\]"):
        MEATPolicy.from_pretrained(edited)


def write_shards(policy: MEATPolicy, folder: Path) -> list[Path]:
    """The policy's weights as `model-0000i-of-0000n.safetensors` shards and their index (the layout LeRobot
    0.7 saves a large policy in)."""
    from huggingface_hub import save_torch_state_dict

    folder.mkdir(parents=True)
    save_torch_state_dict(policy.state_dict(), str(folder), max_shard_size="40KB")
    shards = sorted(folder.glob("model-*-of-*.safetensors"))
    assert len(shards) > 1 and (folder / "model.safetensors.index.json").is_file()
    return shards


def test_every_shard_is_checked_and_a_broken_one_is_named(tmp_path):
    from lerobot_meat.checkpoints import check_weights_files

    config = tiny_config(n_experts=4, moe_layers=["encoder", "decoder"])
    shards = write_shards(MEATPolicy(config), tmp_path / "sharded")
    check_weights_files(MEATPolicy(config), [str(shard) for shard in shards])  # a sound one passes
    with pytest.raises(CheckpointError, match=r"\(\d+ shards\) does not match its config: config.json says "):
        check_weights_files(MEATPolicy(tiny_config(n_experts=3)), [str(shard) for shard in shards])
    broken = shards[-1]
    broken.write_bytes(broken.read_bytes()[:100])
    with pytest.raises(CheckpointError) as error:
        check_weights_files(MEATPolicy(config), [str(shard) for shard in shards])
    assert str(error.value).startswith(f"{broken} cannot be read as safetensors weights")


def test_a_sharded_save_loads_where_lerobot_saves_shards(tmp_path, monkeypatch):
    """LeRobot 0.7 saves a policy above `_max_shard_size` in shards and loads them through
    `_load_checkpoint`, which MEAT's check overrides; 0.4 saves and loads one `model.safetensors` only."""
    from lerobot.policies.pretrained import PreTrainedPolicy

    policy = MEATPolicy(tiny_config(n_experts=4))
    if not hasattr(PreTrainedPolicy, "_max_shard_size"):  # LeRobot 0.4
        policy.save_pretrained(tmp_path / "saved")
        assert sorted(p.name for p in (tmp_path / "saved").glob("model*")) == ["model.safetensors"]
        return
    monkeypatch.setattr(MEATPolicy, "_max_shard_size", "40KB")
    policy.save_pretrained(tmp_path / "saved")
    assert (tmp_path / "saved" / "model.safetensors.index.json").is_file()
    loaded = MEATPolicy.from_pretrained(tmp_path / "saved")
    for name, value in policy.state_dict().items():
        assert value.equal(loaded.state_dict()[name]), name
    shard = sorted((tmp_path / "saved").glob("model-*-of-*.safetensors"))[0]
    shard.write_bytes(shard.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="cannot be read as safetensors weights"):
        MEATPolicy.from_pretrained(tmp_path / "saved")
