"""Memory that MEAT's MoE layers keep between training steps: the tensors of their last `RoutingDecision`.

After a training step (forward, backward, optimizer step), every `SparseMoE` holds its last routing decision
until the next forward. This script counts the bytes of the distinct tensor storages those decisions keep
alive, at the paper's dims with one camera, for the package found on `PYTHONPATH` / in the environment:

    HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/routing_record_memory.py --batch_size=8
"""

import json
import sys
from dataclasses import dataclass

import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_meat import MEATConfig, MEATPolicy
from lerobot_meat.command_line import Command


@dataclass
class RoutingMemoryConfig:
    batch_size: int = 8  # of the training step
    image_height: int = 480  # of the one camera
    image_width: int = 640  # of the one camera

    def __post_init__(self) -> None:
        if min(self.batch_size, self.image_height, self.image_width) < 1:
            raise ValueError("--batch_size, --image_height and --image_width must be >= 1")


def held_bytes(policy: MEATPolicy) -> dict[str, int]:
    """Bytes of the distinct storages referenced by the MoE layers' last routing decisions, by field."""
    seen: set[int] = set()
    by_field: dict[str, int] = {}
    for moe in policy.moe_modules():
        decision = moe.last_routing
        if decision is None:
            continue
        for name, value in vars(decision).items():
            if not isinstance(value, torch.Tensor):
                continue
            storage = value.untyped_storage()
            if storage.data_ptr() in seen:
                continue
            seen.add(storage.data_ptr())
            by_field[name] = by_field.get(name, 0) + storage.nbytes()
    return by_field


def measure(flags: RoutingMemoryConfig) -> None:
    torch.manual_seed(0)
    height, width = flags.image_height, flags.image_width
    config = MEATConfig(
        input_features={
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, height, width)),
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        pretrained_backbone_weights=None,
        device="cpu",
    )
    policy = MEATPolicy(config)
    policy.train()
    b, chunk = flags.batch_size, config.chunk_size
    batch = {
        "observation.images.top": torch.rand(b, 3, height, width),
        "observation.state": torch.randn(b, 14),
        "action": torch.randn(b, chunk, 14),
        "action_is_pad": torch.zeros(b, chunk, dtype=torch.bool),
    }
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-5)
    loss, _ = policy.forward(batch)
    loss.backward()
    optimizer.step()
    by_field = held_bytes(policy)
    print(json.dumps({"batch_size": b, "total_mb": sum(by_field.values()) / 2**20,
                      "by_field_mb": {k: v / 2**20 for k, v in by_field.items()}}, indent=1))  # fmt: skip


COMMAND = Command(
    prog="benchmarks/routing_record_memory.py",
    config_class=RoutingMemoryConfig,
    run=measure,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
