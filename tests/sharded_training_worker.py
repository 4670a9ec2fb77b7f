"""One rank of tests/test_sharded_training.py's FSDP2 run, launched by torchrun:
`torchrun --nproc_per_node=2 sharded_training_worker.py START_WEIGHTS OUT_FILE`.

Builds MEAT from START_WEIGHTS, shards it as LeRobot 0.7's accelerate path does (`fully_shard` per wrap unit,
then the root), trains on this rank's half of the batch, then writes (rank 0) the gathered full state dict
and one `select_action` of the sharded policy into OUT_FILE.
"""

import sys

import torch
import torch.distributed as dist
from safetensors.torch import load_file, save_file

from helpers import tiny_config
from lerobot_meat import MEATPolicy
from test_policy import observation, training_batch

# LeRobot 0.7's `ACTPolicy._fsdp_wrap_modules`, which MEAT inherits (tests/test_sharded_training.py checks).
WRAP_UNITS = ("ACTEncoderLayer", "ACTDecoderLayer")
WORLD_SIZE = 2
STEPS = 3
BATCH_SIZE = 4  # split in halves, one per rank


def sharding_config():
    """No VAE and no dropout: the forward is deterministic, so sharded and single-process runs compare."""
    return tiny_config(
        use_vae=False, moe_layers=["encoder", "decoder"], dropout=0.0, load_balancing="aux_free",
        aux_free_bias_update_rate=0.01,
    )  # fmt: skip


def sharding_batch() -> dict[str, torch.Tensor]:
    """(BATCH_SIZE, ...) training batch whose halves pad the same number of actions: LeRobot 0.7's ACT loss is
    a mean over the real actions, which averages over the ranks as over the whole batch only then."""
    batch = training_batch(BATCH_SIZE)
    batch["action_is_pad"][BATCH_SIZE // WORLD_SIZE] = batch["action_is_pad"][0]
    return batch


def train(policy: MEATPolicy, batch: dict[str, torch.Tensor]) -> None:
    # Plain SGD: the update is linear in the gradient, so the two runs differ by float rounding only (Adam's
    # first steps are sign(g) steps, which rounding flips where a gradient is near zero).
    optimizer = torch.optim.SGD(policy.parameters(), lr=0.05)
    policy.train()
    for _ in range(STEPS):
        loss, _ = policy(batch)  # __call__, as LeRobot 0.7 trains: FSDP2 gathers in forward hooks
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        policy.update()


def main(start: str, out: str) -> None:
    from torch.distributed.checkpoint.state_dict import StateDictOptions, get_model_state_dict
    from torch.distributed.fsdp import fully_shard, register_fsdp_forward_method

    torch.set_num_threads(1)
    dist.init_process_group("gloo")
    rank = dist.get_rank()
    assert dist.get_world_size() == WORLD_SIZE
    try:
        policy = MEATPolicy(sharding_config())
        policy.load_state_dict(load_file(start))
        # The units LeRobot 0.7 wraps (the policy's `_fsdp_wrap_modules`); 0.4 declares none.
        units = getattr(type(policy), "_fsdp_wrap_modules", None) or WRAP_UNITS
        for module in list(policy.modules()):
            if type(module).__name__ in units:
                fully_shard(module)
        fully_shard(policy)
        # The entry points LeRobot 0.7 registers (its `_fsdp_forward_methods`; 0.4 declares none).
        methods = getattr(type(policy), "_fsdp_forward_methods", ("select_action", "predict_action_chunk"))
        for method in methods:
            register_fsdp_forward_method(policy, method)

        half = BATCH_SIZE // WORLD_SIZE
        batch = {key: value[rank * half : (rank + 1) * half] for key, value in sharding_batch().items()}
        train(policy, batch)

        policy.eval()
        policy.reset()
        action = policy.select_action(observation())
        options = StateDictOptions(full_state_dict=True, cpu_offload=True)
        weights = get_model_state_dict(policy, options=options)  # a collective; {} off rank 0
        if rank == 0:
            save_file({**weights, "__action__": action.contiguous()}, out)
        elif weights:
            raise RuntimeError(f"rank {rank} received a full state dict")
        # Both ranks leave together: a rank that tore gloo down while rank 0 was still writing aborted
        # ("terminate called without an active exception") in about one run of five.
        dist.barrier()
    finally:
        dist.destroy_process_group()


if __name__ == "__main__":
    main(*sys.argv[1:])
