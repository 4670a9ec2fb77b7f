"""MEAT under FSDP2 (torch's `fully_shard`), two gloo processes on CPU launched by torchrun, wrapped in the
units LeRobot 0.7's sharded `lerobot-train` wraps (ACT's encoder and decoder layers, which hold MEAT's MoE
blocks).

LeRobot 0.7's own FSDP path (`--parallelism.dp_shard`) runs only on accelerators: accelerate refuses a
sharded run on CPU (tests/test_lerobot_cli.py holds that refusal). So the sharding itself is driven here as
accelerate drives it on a GPU (`sharded_training_worker.py`), and sharded training must give what one process
gives on the whole batch: the weights, the aux-free bias (whose load is summed over the ranks before each
update) and an action of the sharded policy.
"""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from safetensors.torch import load_file, save_file

from helpers import tiny_config
from lerobot_meat import MEATPolicy
from sharded_training_worker import WORLD_SIZE, WRAP_UNITS, sharding_batch, sharding_config, train
from test_policy import observation

pytestmark = pytest.mark.slow
TESTS = Path(__file__).parent


def test_meat_inherits_lerobots_wrap_units_and_they_hold_its_moe_blocks():
    policy = MEATPolicy(tiny_config())
    assert policy.moe_modules()
    declared = getattr(type(policy), "_fsdp_wrap_modules", None)
    # LeRobot 0.4 has no FSDP path (no declaration); 0.7's ACTPolicy declares the units MEAT inherits.
    assert (declared is None) == (getattr(PreTrainedPolicy, "_fsdp_wrap_modules", "absent") == "absent")
    if declared is not None:
        assert tuple(declared) == WRAP_UNITS
    units = [m for m in policy.modules() if type(m).__name__ in WRAP_UNITS]
    moe_in_units = {id(moe) for unit in units for moe in unit.modules() if moe in policy.moe_modules()}
    assert moe_in_units == {id(moe) for moe in policy.moe_modules()}


def test_fsdp2_sharded_training_equals_one_process_on_the_whole_batch(tmp_path):
    torch.manual_seed(0)
    reference = MEATPolicy(sharding_config())
    start = tmp_path / "start.safetensors"
    save_file(reference.state_dict(), start)

    out = tmp_path / "sharded.safetensors"
    torchrun = Path(sys.executable).parent / "torchrun"
    command = [str(torchrun), f"--nproc_per_node={WORLD_SIZE}", "--master_port=29547",
               str(TESTS / "sharded_training_worker.py"), str(start), str(out)]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    sharded = load_file(out)
    sharded_action = sharded.pop("__action__")

    train(reference, sharding_batch())
    expected = reference.state_dict()
    assert sharded.keys() == expected.keys()
    biases = [name for name in expected if name.endswith("expert_bias")]
    assert biases and any(expected[name].abs().sum() > 0 for name in biases)  # the aux-free update ran
    for name, value in expected.items():
        torch.testing.assert_close(
            sharded[name], value, rtol=1e-5, atol=1e-6, msg=lambda m, n=name: f"{n}: {m}"
        )
    initial = load_file(start)
    assert any(not torch.equal(expected[name], initial[name]) for name in expected if ".experts." in name)

    reference.eval()
    reference.reset()
    torch.testing.assert_close(sharded_action, reference.select_action(observation()), rtol=1e-5, atol=1e-6)
