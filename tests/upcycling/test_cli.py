"""`lerobot-meat-upcycle` on an ACT checkpoint laid out as lerobot-train saves it, then fine-tuning the result
with `lerobot-train --policy.path`."""

import os
import subprocess
from pathlib import Path

import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.act.processor_act import make_act_pre_post_processors
from lerobot.policies.factory import make_pre_post_processors

from helpers import train_command, write_tiny_dataset
from lerobot_meat import MEATPolicy
from lerobot_meat.upcycling.cli import main


@pytest.fixture(scope="module")
def act_checkpoint(tmp_path_factory, act) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("upcycle")
    dataset = write_tiny_dataset(base / "data")
    out = base / "act" / "pretrained_model"
    act.save_pretrained(out)
    stats = LeRobotDatasetMetadata("local/tiny", root=dataset).stats
    for processor in make_act_pre_post_processors(act.config, dataset_stats=stats):
        processor.save_pretrained(out)
    return dataset, out


def test_the_command_writes_a_meat_checkpoint_with_acts_processors(act_checkpoint, tmp_path, capsys):
    _, act_path = act_checkpoint
    out = tmp_path / "meat"
    assert main([f"--act.path={act_path}", f"--output_dir={out}", "--policy.n_shared_experts=0",
                 '--policy.moe_layers=["encoder", "decoder"]']) == 0  # fmt: skip
    meat = MEATPolicy.from_pretrained(out).eval()
    act = ACTPolicy.from_pretrained(act_path).eval()
    assert meat.config.n_shared_experts == 0 and meat.config.moe_layers == ["encoder", "decoder"]
    pre_meat, _ = make_pre_post_processors(meat.config, pretrained_path=str(out))
    pre_act, _ = make_pre_post_processors(act.config, pretrained_path=str(act_path))
    observation = {"observation.state": torch.randn(14), "observation.images.top": torch.rand(3, 24, 32)}
    with torch.no_grad():
        chunk_meat = meat.predict_action_chunk(pre_meat(dict(observation)))
        chunk_act = act.predict_action_chunk(pre_act(dict(observation)))
    torch.testing.assert_close(chunk_meat, chunk_act)  # the same normalization and the same actions


def test_bad_checkpoints_and_existing_outputs_are_one_line(act_checkpoint, tmp_path, capsys):
    _, act_path = act_checkpoint
    meat_path = tmp_path / "meat"
    assert main([f"--act.path={act_path}", f"--output_dir={meat_path}"]) == 0
    capsys.readouterr()
    cases = [
        ([f"--act.path={meat_path}", f"--output_dir={tmp_path / 'x'}"], "is a 'meat' checkpoint"),
        (
            [f"--act.path={tmp_path / 'none'}", f"--output_dir={tmp_path / 'y'}"],
            "cannot load a policy config",
        ),
        ([f"--act.path={act_path}", f"--output_dir={meat_path}"], "already exists; pass --overwrite=true"),
        ([f"--act.path={act_path}", f"--output_dir={tmp_path / 'z'}", "--policy.top_k=9"], "top_k"),
        ([f"--act.path={act_path}", f"--output_dir={tmp_path / 'z'}", "--policy.dim_model=8"], "dim_model"),
        ([f"--act.path={act_path}"], "--output_dir is required"),
        ([f"--output_dir={tmp_path / 'z'}"], "--act.path is required"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("lerobot-meat-upcycle: error: ") and message in err, err
    assert not (tmp_path / "z").exists() and not (tmp_path / "z.partial").exists()


def test_an_output_dir_overlapping_the_act_checkpoint_or_not_a_checkpoint_is_refused(
    act_checkpoint, tmp_path, capsys
):
    _, act_path = act_checkpoint
    before = {path.name: path.read_bytes() for path in act_path.iterdir()}
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results.csv").write_text("1,2")
    cases = [
        (act_path, f"the destination {act_path} is the input {act_path}"),
        (act_path.parent, f"the destination {act_path.parent} contains the input {act_path}"),
        (act_path / "meat", f"the destination {act_path / 'meat'} lies inside the input {act_path}"),
        (mine, f"{mine} is not a policy checkpoint (no config.json or model.safetensors; found results.csv)"),
    ]
    for output_dir, message in cases:
        assert main([f"--act.path={act_path}", f"--output_dir={output_dir}", "--overwrite=true"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("lerobot-meat-upcycle: error: ") and message in err and "\n" not in err, err
    assert {path.name: path.read_bytes() for path in act_path.iterdir()} == before
    assert (mine / "results.csv").read_text() == "1,2"
    assert PreTrainedConfig.from_pretrained(act_path).type == "act"


def test_a_truncated_act_checkpoint_is_one_line_and_exit_code_2(act_checkpoint, tmp_path, capsys):
    _, act_path = act_checkpoint
    broken = tmp_path / "broken"
    broken.mkdir()
    for path in act_path.iterdir():
        (broken / path.name).write_bytes(path.read_bytes())
    weights = broken / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    assert main([f"--act.path={broken}", f"--output_dir={tmp_path / 'meat'}"]) == 2
    err = capsys.readouterr().err.strip()
    expected = f"lerobot-meat-upcycle: error: {weights} cannot be read as safetensors weights"
    assert err.startswith(expected), err
    assert "\n" not in err and not (tmp_path / "meat").exists()


@pytest.mark.host_line
@pytest.mark.slow
def test_lerobot_train_fine_tunes_the_upcycled_checkpoint(act_checkpoint, tmp_path):
    dataset, act_path = act_checkpoint
    assert main([f"--act.path={act_path}", f"--output_dir={tmp_path / 'meat'}"]) == 0
    out = tmp_path / "train"
    train = train_command(dataset, "local/tiny", out, policy=[f"--policy.path={tmp_path / 'meat'}"])
    result = subprocess.run(
        train, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    tuned = MEATPolicy.from_pretrained(out / "checkpoints" / "000002" / "pretrained_model")
    assert tuned.config.type == "meat" and len(tuned.moe_modules()) == 3 * 1  # VAE, encoder, decoder: 1 each
