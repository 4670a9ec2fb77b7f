"""Sparse upcycling of ACT checkpoints into MEAT (`upcycle`: the weights; `checkpoint`: directories and Hub
ids; `cli`: `lerobot-meat-upcycle`)."""

from lerobot_meat.upcycling.checkpoint import upcycle_checkpoint
from lerobot_meat.upcycling.upcycle import UpcyclingError, upcycle, upcycled_config

__all__ = ["UpcyclingError", "upcycle", "upcycle_checkpoint", "upcycled_config"]
