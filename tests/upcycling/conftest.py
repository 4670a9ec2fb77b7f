"""A tiny trained ACT and its batches, shared by the upcycling tests."""

import pytest
import torch
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy

from helpers import IMAGE_SHAPE, STATE_DIM, TINY_DIMS, tiny_config


def trained_act() -> ACTPolicy:
    """A tiny ACT with non-trivial weights (a few optimizer steps away from its initialization)."""
    meat_fields = {"n_experts", "top_k", "n_shared_experts", "moe_layers", "load_balancing"}
    features = {k: v for k, v in vars(tiny_config()).items() if k in ("input_features", "output_features")}
    values = {k: v for k, v in TINY_DIMS.items() if k not in meat_fields}
    torch.manual_seed(0)
    act = ACTPolicy(ACTConfig(**features, **values, device="cpu"))
    optimizer = torch.optim.AdamW(act.parameters(), lr=1e-2)
    for _ in range(3):
        loss, _ = act.forward(batch())
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    return act.eval()


def batch(size: int = 2) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    chunk = TINY_DIMS["chunk_size"]
    return {
        "observation.images.top": torch.rand(size, 3, *IMAGE_SHAPE[:2], generator=generator),
        "observation.state": torch.randn(size, STATE_DIM, generator=generator),
        "action": torch.randn(size, chunk, STATE_DIM, generator=generator),
        "action_is_pad": torch.zeros(size, chunk, dtype=torch.bool),
    }


@pytest.fixture(scope="session")
def act() -> ACTPolicy:
    return trained_act()


@pytest.fixture
def make_batch():
    return batch
