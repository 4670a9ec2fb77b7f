"""Memory that MEAT's MoE layers keep between training steps: the tensors of their last `RoutingDecision`.

After a training step (forward, backward, optimizer step), every `SparseMoE` holds its last routing decision
until the next forward. This script counts the bytes of the distinct tensor storages those decisions keep
alive, at the paper's dims with one camera, for the package found on `PYTHONPATH` / in the environment:

    HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/routing_record_memory.py --batch-size 8
"""

import argparse
import json

import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_meat import MEATConfig, MEATPolicy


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=640)
    args = parser.parse_args()
    torch.manual_seed(0)
    config = MEATConfig(
        input_features={
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, args.height, args.width)),
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        pretrained_backbone_weights=None,
        device="cpu",
    )
    policy = MEATPolicy(config)
    policy.train()
    b, chunk = args.batch_size, config.chunk_size
    batch = {
        "observation.images.top": torch.rand(b, 3, args.height, args.width),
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


if __name__ == "__main__":
    main()
