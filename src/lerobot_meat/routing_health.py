"""Training-time routing health: the cheap per-step routing figures and the collapse warning.

`routing_health` turns the MoE layers' last routing decisions into the figures `MEATPolicy.forward` logs.
`CollapseMonitor.update` takes the effective number of experts of every MoE layer at one training step
(eq. 14, 1 = everything on one expert, N = uniform) and logs a warning when a layer stays below `threshold`
for `patience` consecutive steps. It keeps one integer counter per layer and does a few numpy comparisons per
call (its cost per step is measured in docs/routing.md). Part of the policy core: it imports no lab module.
"""

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from lerobot_meat.moe import RoutingDecision

logger = logging.getLogger(__name__)


def effective_experts_from_counts(counts) -> np.ndarray:
    """exp(entropy) of each row of top-K counts, vectorized (eq. 14 without the epsilon).

    Args:
        counts: (L, N) non-negative top-K assignment counts per layer.

    Returns:
        (L,) effective experts in [1, N]; rows with no token give NaN.
    """
    c = np.asarray(counts, dtype=np.float64)
    total = c.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = c / total
        entropy = -np.where(u > 0, u * np.log(np.where(u > 0, u, 1.0)), 0.0).sum(axis=-1)
    return np.where(total[..., 0] > 0, np.exp(entropy), np.nan)


class CollapseMonitor:
    """Warn (logging.warning) when a layer's effective experts stay < threshold for `patience` steps in a row.

    A layer warns once per collapse; it is re-armed when its effective experts come back to >= threshold.

    Args:
        threshold: Effective experts below this count as collapsed (1.1: nearly every token on one expert).
        patience: Consecutive collapsed steps before the warning (M).
        layer_names: Names for the messages; by default the keys of the first mapping given, or "layer i".
    """

    def __init__(self, threshold: float = 1.1, patience: int = 100, layer_names: Sequence[str] | None = None):
        if patience < 1:
            raise ValueError(f"patience must be >= 1, got {patience}")
        self.threshold = float(threshold)
        self.patience = int(patience)
        self.layer_names = list(layer_names) if layer_names is not None else None
        self.streak: np.ndarray | None = None  # (L,) consecutive collapsed steps per layer
        self.warned: np.ndarray | None = None  # (L,) bool, warned during the current collapse
        self.step = 0

    def update(self, effective_experts: Sequence[float] | Mapping[str, float] | np.ndarray) -> list[str]:
        """Feed one training step's effective experts per layer; returns the layers that warned now.

        Args:
            effective_experts: (L,) values in layer order, or a layer name -> value mapping. NaN (a layer
                that saw no token) neither extends nor breaks a streak.
        """
        if isinstance(effective_experts, Mapping):
            if self.layer_names is None:
                self.layer_names = [str(k) for k in effective_experts]
            values = np.fromiter(effective_experts.values(), dtype=np.float64, count=len(effective_experts))
        else:
            values = np.asarray(effective_experts, dtype=np.float64).ravel()
        if self.streak is None or self.streak.shape != values.shape:
            self.streak = np.zeros(values.shape, dtype=np.int64)
            self.warned = np.zeros(values.shape, dtype=bool)
        self.step += 1
        known = ~np.isnan(values)
        collapsed = known & (values < self.threshold)
        recovered = known & ~collapsed
        self.streak[collapsed] += 1
        self.streak[recovered] = 0
        self.warned[recovered] = False
        fire = collapsed & (self.streak >= self.patience) & ~self.warned
        if not fire.any():
            return []
        self.warned |= fire
        names = []
        for i in np.flatnonzero(fire):
            name = self.layer_names[i] if self.layer_names and i < len(self.layer_names) else f"layer {i}"
            names.append(name)
            logger.warning(
                "MoE routing collapse: %s has had %.3f effective experts (< %.2f) for %d consecutive steps "
                "(step %d); nearly all tokens go to one expert. Consider load_balancing=aux_loss, a larger "
                "router_aux_loss_coef or aux_free_bias_update_rate.",
                name,
                values[i],
                self.threshold,
                self.streak[i],
                self.step,
            )
        return names

    def state_dict(self) -> dict:
        """What a resumed run needs to go on counting (JSON-serializable); threshold and patience come from
        the config."""
        return {
            "step": self.step,
            "layer_names": self.layer_names,
            "streak": None if self.streak is None else self.streak.tolist(),
            "warned": None if self.warned is None else self.warned.tolist(),
        }

    def load_state_dict(self, state: Mapping) -> None:
        """Restore `state_dict()`'s counters (a run resumed from a checkpoint keeps each layer's streak)."""
        self.step = int(state["step"])
        self.layer_names = None if state["layer_names"] is None else list(state["layer_names"])
        self.streak = None if state["streak"] is None else np.asarray(state["streak"], dtype=np.int64)
        self.warned = None if state["warned"] is None else np.asarray(state["warned"], dtype=bool)


HEALTH_KEYS = ("routing_entropy_mean", "routing_entropy_min", "routing_effective_experts_min")


def routing_health_tensors(decisions: list[RoutingDecision]) -> tuple[Tensor, Tensor]:
    """The figures of `routing_health` as tensors on the decisions' device, with no host read.

    Torch ops only, so a compiled training forward can compute them inside its graph and the host reads
    them later, once.

    Returns:
        (3,) float32 figures in `HEALTH_KEYS` order, and (L,) effective experts (NaN for a layer with no
        token).
    """
    counts = torch.stack([decision.tokens_per_expert for decision in decisions]).float()  # (L, N)
    n_experts = counts.shape[1]
    total = counts.sum(-1, keepdim=True)
    share = counts / total.clamp(min=1)
    entropy = -torch.where(share > 0, share * share.clamp(min=1e-30).log(), torch.zeros_like(share)).sum(-1)
    effective = torch.where(total[:, 0] > 0, entropy.exp(), torch.full_like(entropy, float("nan")))
    normalized = entropy / math.log(n_experts) if n_experts > 1 else torch.ones_like(entropy)
    normalized = torch.where(effective.isnan(), effective, normalized)
    figures = torch.stack([normalized.nanmean(), _nanmin(normalized), _nanmin(effective)])
    return figures, effective


def _nanmin(values: Tensor) -> Tensor:
    """Minimum over the non-NaN entries of a 1-d tensor (NaN when there is none), as np.nanmin."""
    smallest = torch.where(values.isnan(), torch.full_like(values, float("inf")), values).min()
    return torch.where(
        smallest.isinf() & values.isnan().all(), torch.full_like(smallest, float("nan")), smallest
    )


def routing_health(decisions: list[RoutingDecision]) -> tuple[dict[str, float], np.ndarray]:
    """Cheap per-step routing figures over MoE layers for the training log, and (L,) effective experts.

    One host read for all of it (`routing_health_tensors`, then a single transfer).
    """
    figures, effective = routing_health_tensors(decisions)
    values = torch.cat([figures, effective]).cpu().numpy().astype(np.float64)
    return dict(zip(HEALTH_KEYS, map(float, values[:3]), strict=True)), values[3:]
