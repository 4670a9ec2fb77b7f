"""`lerobot-meat-upcycle`: a MEAT checkpoint from a trained ACT checkpoint.

    lerobot-meat-upcycle --act.path=outputs/train/act/checkpoints/last/pretrained_model \\
        --output_dir=outputs/upcycled --policy.n_shared_experts=0
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from lerobot_meat.command_line import Command, CommandError
from lerobot_meat.upcycling.checkpoint import upcycle_checkpoint
from lerobot_meat.upcycling.upcycle import UpcyclingError


@dataclass
class ActCheckpointConfig:
    """`--act.path`: the ACT checkpoint to upcycle (no device: the weights are copied, not run)."""

    path: str | None = None  # an ACT pretrained_model folder or a Hub repo id


@dataclass
class UpcycledPolicyConfig:
    """`--policy.*`: the MEAT options an upcycled checkpoint may set; the rest of its config is the ACT
    checkpoint's. An option left unset takes MEAT's default."""

    n_experts: int | None = None  # routed experts per MoE layer
    top_k: int | None = None  # routed experts per token
    n_shared_experts: int | None = None  # 1 (default): ACT's FFN stays a shared expert; 0: no shared one
    moe_layers: list[str] | None = None  # the stacks with MoE layers, e.g. '[encoder,decoder]'
    load_balancing: str | None = None  # aux_loss or aux_free
    router_aux_loss_coef: float | None = None
    aux_free_bias_update_rate: float | None = None

    def options(self) -> dict[str, Any]:
        """The options that were set, as `upcycle` takes them."""
        return {
            item.name: getattr(self, item.name)
            for item in fields(self)
            if getattr(self, item.name) is not None
        }


# MEAT's options an upcycled checkpoint may set (the experiment plans check a model's flags against them).
MEAT_FLAGS = tuple(item.name for item in fields(UpcycledPolicyConfig))


@dataclass
class UpcycleConfig:
    act: ActCheckpointConfig = field(default_factory=ActCheckpointConfig)
    output_dir: Path | None = None  # the MEAT checkpoint folder to write
    policy: UpcycledPolicyConfig = field(default_factory=UpcycledPolicyConfig)
    noise_std: float = 0.0  # relative noise on the routed experts
    seed: int = 0  # seeds the routers and the noise
    overwrite: bool = False  # replace an existing --output_dir

    def __post_init__(self) -> None:
        if self.act.path is None:
            raise ValueError("--act.path is required: the ACT checkpoint to upcycle")
        if self.output_dir is None:
            raise ValueError("--output_dir is required: where to write the MEAT checkpoint")
        if self.noise_std < 0:
            raise ValueError(f"--noise_std must be >= 0, got {self.noise_std}")


def upcycle(config: UpcycleConfig) -> None:
    try:
        out = upcycle_checkpoint(
            config.act.path,
            config.output_dir,
            config.overwrite,
            noise_std=config.noise_std,
            seed=config.seed,
            **config.policy.options(),
        )
    except (UpcyclingError, ValueError, FileExistsError) as error:
        raise CommandError(str(error)) from error
    print(f"MEAT checkpoint upcycled from {config.act.path}: {out}")


COMMAND = Command(
    prog="lerobot-meat-upcycle",
    config_class=UpcycleConfig,
    run=upcycle,
    description="Sparse upcycling: every ACT weight kept, each routed expert initialized from ACT's FFN. "
    "Fine-tune the result with lerobot-train --policy.path=<--output_dir>.",
    exit_status="exit status: 0 when the checkpoint is written; 2 for a bad flag, an --act.path that is not "
    "an ACT checkpoint or does not load, or an --output_dir that exists (without --overwrite=true), "
    "overlaps --act.path or is not a policy checkpoint (one line); 130 on Ctrl-C (no --output_dir is left, "
    "an existing one is kept)",
    interrupted="interrupted; nothing was written to --output_dir (an existing checkpoint there is kept)",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
