"""LeRobot's own CLIs on MEAT, as subprocesses: lerobot-train (+resume), lerobot-eval, torchrun DDP, FSDP2."""

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from helpers import TINY_POLICY_FLAGS, tiny_config, write_tiny_dataset
from lerobot_meat import MEATConfig, MEATPolicy, make_meat_pre_post_processors
from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.modeling_meat import COLLAPSE_MONITOR_STATE_FILE

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
RATE = 0.01


def run(cmd: list[str], cwd: Path, timeout: int = 600) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{output[-4000:]}"
    return output


def train_flags(dataset: Path, output_dir: Path, steps: int, batch_size: int = 2) -> list[str]:
    return [
        "--dataset.repo_id=local/tiny",
        f"--dataset.root={dataset}",
        f"--output_dir={output_dir}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        "--log_freq=1",
        f"--batch_size={batch_size}",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        *tracking_off_flags(),
    ]


def expert_biases(checkpoint: Path) -> dict[str, torch.Tensor]:
    weights = load_file(checkpoint / "pretrained_model" / "model.safetensors")
    return {name: value for name, value in weights.items() if name.endswith("expert_bias")}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny")


@pytest.fixture(scope="module")
def trained_run(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train") / "run"
    flags = [
        "--policy.type=meat",
        *TINY_POLICY_FLAGS,
        "--policy.load_balancing=aux_free",
        f"--policy.aux_free_bias_update_rate={RATE}",
    ]
    log = run([str(BIN / "lerobot-train"), *flags, *train_flags(dataset, out, steps=10)], cwd=out.parent)
    (out.parent / "train.log").write_text(log)
    return out


def test_routing_metrics_are_logged_beside_acts_losses(trained_run):
    """Where the installed lerobot-train logs the policy's loss dict (LeRobot 0.7's metrics tracker: console
    and Trackio; 0.4 sends it to wandb only), MEAT's routing figures are in every line with ACT's l1_loss."""
    from lerobot.utils.logging_utils import MetricsTracker

    lines = [
        line for line in (trained_run.parent / "train.log").read_text().splitlines() if "l1_loss" in line
    ]
    assert bool(lines) == hasattr(MetricsTracker, "update_metrics"), lines[:3]
    for line in lines:
        for name in ("router_aux_loss", "routing_entropy_mean", "routing_effective_experts_min"):
            assert name in line, line


def test_lerobot_train_saves_a_meat_checkpoint(trained_run):
    checkpoint = trained_run / "checkpoints" / "000010"
    config = json.loads((checkpoint / "pretrained_model" / "config.json").read_text())
    assert config["type"] == "meat" and config["load_balancing"] == "aux_free"
    biases = expert_biases(checkpoint)
    assert len(biases) == 3  # one MoE layer in each of the three tiny stacks
    # Ten sign updates of +-RATE (or 0) each: the bias is a multiple of RATE within [-10 RATE, 10 RATE].
    for bias in biases.values():
        assert bias.abs().max() <= 10 * RATE + 1e-6
        torch.testing.assert_close(bias / RATE, (bias / RATE).round(), atol=1e-4, rtol=0)


def test_resume_restores_the_aux_free_bias(trained_run):
    before = expert_biases(trained_run / "checkpoints" / "000010")
    # If resume started from a zero bias, two more steps could not leave it further than 2 RATE from zero.
    assert max(b.abs().max() for b in before.values()) > 4 * RATE, "the run did not move the bias far enough"
    config_path = trained_run / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    run(
        [
            str(BIN / "lerobot-train"),
            f"--config_path={config_path}",
            "--resume=true",
            "--steps=12",
            "--save_freq=12",
        ],
        cwd=trained_run.parent,
    )
    after = expert_biases(trained_run / "checkpoints" / "000012")
    for name, bias in after.items():
        assert (bias - before[name]).abs().max() <= 2 * RATE + 1e-6, name
    # The collapse monitor's counters are training state (not weights), and the resumed run went on from them.
    steps = {}
    for step in ("000010", "000012"):
        state_file = trained_run / "checkpoints" / step / "training_state" / COLLAPSE_MONITOR_STATE_FILE
        state = json.loads(state_file.read_text())
        assert len(state["streak"]) == len(state["layer_names"]) == 3
        steps[step] = state["step"]
    assert steps == {"000010": 10, "000012": 12}
    pretrained_dir = trained_run / "checkpoints" / "000012" / "pretrained_model"
    assert not (pretrained_dir / COLLAPSE_MONITOR_STATE_FILE).exists()


def test_lerobot_eval_runs_a_checkpoint_in_gym_aloha(trained_run, tmp_path):
    checkpoint = trained_run / "checkpoints" / "000010" / "pretrained_model"
    run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={checkpoint}",
            "--env.type=aloha",
            "--env.task=AlohaTransferCube-v0",
            "--env.episode_length=12",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
    )
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert len(info["per_task"][0]["metrics"]["max_rewards"]) == 1


def test_torchrun_ddp_trains_with_an_expert_that_gets_no_token(dataset, tmp_path):
    """Two gloo processes through LeRobot's Accelerator; expert 3 is never chosen, yet DDP does not fail."""
    policy = MEATPolicy(tiny_config(load_balancing="none"))
    for moe in policy.moe_modules():
        moe.expert_bias[3] = -1e4  # selection only: expert 3 never makes any token's top-2
    start = tmp_path / "start"
    policy.save_pretrained(start)
    for processor in make_meat_pre_post_processors(policy.config, dataset_stats=None):
        processor.save_pretrained(start)

    out = tmp_path / "ddp"
    log = run(
        [
            str(BIN / "torchrun"),
            "--nproc_per_node=2",
            "--master_port=29533",
            str(BIN / "lerobot-train"),
            f"--policy.path={start}",
            *train_flags(dataset, out, steps=3),
        ],
        cwd=tmp_path,
    )
    # 0.4: "Effective batch size: 2 x 2 = 4"; 0.7: "... 2 x 2 dp workers x 1 grad accum = 4 (topology ...)"
    assert re.search(r"Effective batch size: 2 x 2\b.*= 4\b", log), log[-3000:]
    weights = load_file(out / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors")
    started = policy.state_dict()
    unused = [name for name in weights if ".experts.3." in name]
    used = [name for name in weights if ".experts.0." in name]
    assert unused and all(torch.equal(weights[name], started[name]) for name in unused)
    assert any(not torch.equal(weights[name], started[name]) for name in used)


def test_lerobots_sharded_training_refuses_a_cpu_run_before_any_step(dataset, tmp_path):
    """LeRobot 0.7's FSDP2 path (`--parallelism.dp_shard`) is for accelerators: on CPU accelerate refuses it
    before any step, and nothing is written. MEAT's sharding is tested without it (test_sharded_training.py);
    when this stops failing, LeRobot runs FSDP2 on CPU and that test can go through lerobot-train instead.
    LeRobot 0.4 has no sharded training."""
    from lerobot.configs.train import TrainPipelineConfig

    if "parallelism" not in {f.name for f in dataclasses.fields(TrainPipelineConfig)}:
        assert not hasattr(MEATPolicy, "_fsdp_wrap_modules")
        return
    out = tmp_path / "fsdp"
    command = [str(BIN / "torchrun"), "--nproc_per_node=2", "--master_port=29535", str(BIN / "lerobot-train"),
               "--policy.type=meat", *TINY_POLICY_FLAGS, *train_flags(dataset, out, steps=2),
               "--parallelism.dp_shard=2"]  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode != 0, output[-3000:]
    assert "ParallelismConfig is only compatible" in output and "MULTI_CPU" in output, output[-3000:]
    assert not re.search(r"\bstep:\d", output) and not (out / "checkpoints").exists()  # --log_freq=1: no step


def test_lerobot_eval_on_aloha_fast_and_stage_table(trained_run, tmp_path):
    checkpoint = trained_run / "checkpoints" / "000010" / "pretrained_model"
    run([str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=aloha_fast",
         "--env.task=AlohaTransferCube-v0", "--env.observation_height=24", "--env.observation_width=32",
         "--env.shadows=false", "--env.visualization_height=48", "--env.visualization_width=64",
         "--env.episode_length=15", "--eval.n_episodes=2", "--eval.batch_size=2", "--policy.device=cpu",
         f"--output_dir={tmp_path / 'eval'}"], cwd=tmp_path)  # fmt: skip
    info_path = tmp_path / "eval" / "eval_info.json"
    assert len(json.loads(info_path.read_text())["per_task"][0]["metrics"]["max_rewards"]) == 2
    table = run([str(BIN / "lerobot-meat-stages"), f"--eval_info=[{info_path}]", "--task=transfer_cube"],
                cwd=tmp_path)  # fmt: skip
    assert "| model | Touch | Lift | Transfer |" in table


def test_lerobot_train_on_a_recorded_scripted_dataset(tmp_path):
    root = tmp_path / "scripted"
    log = run([str(BIN / "lerobot-meat-scripted"), "--task=transfer_cube", "--dataset.num_episodes=2",
               f"--dataset.root={root}", "--cameras=[]", "--environment_state=true",
               "--episode_length=60"], cwd=tmp_path)  # fmt: skip
    assert "saved to" in log and (root / "scripted_summary.json").is_file()
    flags = ["--policy.type=meat", *TINY_POLICY_FLAGS]
    out = tmp_path / "train"
    run([str(BIN / "lerobot-train"), *flags, *train_flags(root, out, steps=2)], cwd=tmp_path)
    config = json.loads((out / "checkpoints" / "000002" / "pretrained_model" / "config.json").read_text())
    assert set(config["input_features"]) == {"observation.state", "observation.environment_state"}


def test_lora_fine_tuning_needs_no_target_list_and_its_adapter_evaluates(trained_run, dataset, tmp_path):
    """`lerobot-train --policy.path=<MEAT checkpoint> --peft.method_type=LORA`: MEAT's default targets, only
    adapter weights saved (the base stays the checkpoint's, the aux-free bias frozen with it), and
    `lerobot-eval --policy.path=<adapter>` loads the base and the adapter through LeRobot's PEFT branch."""
    base = trained_run / "checkpoints" / "000010" / "pretrained_model"
    out = tmp_path / "lora"
    flags = [f"--policy.path={base}", "--peft.method_type=LORA", "--peft.r=4"]
    flags += train_flags(dataset, out, steps=3)
    run([str(BIN / "lerobot-train"), *flags], cwd=tmp_path)
    adapter = out / "checkpoints" / "000003" / "pretrained_model"
    adapter_config = json.loads((adapter / "adapter_config.json").read_text())
    assert adapter_config["base_model_name_or_path"] == str(base)
    assert not (adapter / "model.safetensors").exists()
    adapted = load_file(adapter / "adapter_model.safetensors")
    assert adapted and all("lora_" in name for name in adapted), sorted(adapted)[:5]
    for kind in (".experts.0.linear1.", ".shared_expert.linear2.", ".self_attn.", ".multihead_attn."):
        assert any(kind in name for name in adapted), kind
    assert not any(".router." in name for name in adapted)
    # LoRA's B starts at zero: three steps moved it, so the adapter does change the policy.
    assert any(value.abs().max() > 0 for name, value in adapted.items() if "lora_B" in name)

    run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={adapter}",
            "--env.type=aloha",
            "--env.task=AlohaTransferCube-v0",
            "--env.episode_length=8",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
    )
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1


def test_mixed_precision_training_through_the_lines_own_flag(dataset, tmp_path):
    """bf16 autocast in `lerobot-train` where the installed line has a flag for it (0.7's
    `--accelerator.mixed_precision`); LeRobot 0.4's training has none, and its autocast path is
    tests/test_compile.py's bfloat16 test."""
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_meat.compat import mixed_precision_flags

    flags = mixed_precision_flags("bf16")
    has_accelerator = "accelerator" in {f.name for f in dataclasses.fields(TrainPipelineConfig)}
    assert (flags is not None) == has_accelerator
    if flags is None:
        assert "use_amp" in {f.name for f in dataclasses.fields(MEATConfig)}  # accepted, not read in training
        return
    out = tmp_path / "bf16"
    log = run([str(BIN / "lerobot-train"), "--policy.type=meat", *TINY_POLICY_FLAGS,
               *train_flags(dataset, out, steps=2), *flags], cwd=tmp_path)  # fmt: skip
    checkpoint = out / "checkpoints" / "000002" / "pretrained_model"
    train_config = json.loads((checkpoint / "train_config.json").read_text())
    assert train_config["accelerator"]["mixed_precision"] == "bf16"
    losses = [float(value) for value in re.findall(r"(?<!\w)loss:(\S+)", log)]
    assert losses and all(math.isfinite(loss) for loss in losses), log[-2000:]
