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
