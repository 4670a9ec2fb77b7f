"""The follower's safety checks, the same on the real and the simulated arm.

Three layers, applied to every action in this order:
1. refused (an `UnsafeActionError` naming the key): a missing key or one that is not an action feature, a
   value that is not a number (a string, a bool), a NaN or infinite value, a joint target
   outside the arm's limits, an end-effector value outside [-0.5, 1.5] (it is thresholded at 0.5);
2. clipped into the configured workspace limits (`joint_limits`, narrower than the arm's);
3. clipped to at most `max_relative_target` radians from the present joint positions per control step, the
   way LeRobot's `max_relative_target` caps its followers.
"""

import contextlib
import logging
import numbers
from dataclasses import dataclass

import numpy as np

from lerobot_meat.robots.lite6.arm import JOINT_LIMITS, JOINTS, KEYS, lower_upper

logger = logging.getLogger(__name__)
# The end-effector is open / closed, thresholded at 0.5; a policy regresses it and overshoots a little, so a
# margin around [0, 1] is accepted and anything further is refused as a sign of wrong (un-normalised) output.
END_EFFECTOR_RANGE = (-0.5, 1.5)


class UnsafeActionError(ValueError):
    """An action the follower refuses to send."""


@dataclass(frozen=True)
class SafetyLimits:
    """Workspace limits (6,) in radians and the per-step cap (6,) in radians (None: no cap)."""

    lower: np.ndarray
    upper: np.ndarray
    max_step: np.ndarray | None

    @classmethod
    def from_config(
        cls, joint_limits: list[list[float]] | None, max_relative_target: float | list[float] | None
    ) -> "SafetyLimits":
        """Validate the config's values (field names as on the command line) and build the limits."""
        hard_lower, hard_upper = lower_upper()
        if joint_limits is None:
            lower, upper = hard_lower, hard_upper
        else:
            limits = np.asarray(joint_limits, dtype=np.float64)
            if limits.shape != (len(JOINTS), 2) or not np.isfinite(limits).all():
                raise ValueError(
                    f"`joint_limits` must be 6 finite [lower, upper] pairs in radians, got {joint_limits!r}"
                )
            lower, upper = limits[:, 0], limits[:, 1]
            outside = (lower < hard_lower - 1e-9) | (upper > hard_upper + 1e-9) | (lower >= upper)
            if outside.any():
                bad = [JOINTS[i] for i in np.flatnonzero(outside)]
                raise ValueError(
                    f"`joint_limits` of {bad} must be lower < upper within the arm's limits {JOINT_LIMITS}"
                )
        max_step = None
        if max_relative_target is not None:
            max_step = np.broadcast_to(np.asarray(max_relative_target, dtype=np.float64), (len(JOINTS),))
            if max_step.shape != (len(JOINTS),) or not (np.isfinite(max_step).all() and (max_step > 0).all()):
                raise ValueError(
                    "`max_relative_target` must be a positive number of radians or 6 of them, got "
                    f"{max_relative_target!r}"
                )
            max_step = max_step.copy()
        return cls(lower=lower, upper=upper, max_step=max_step)


def _number(key: str, value: object) -> float:
    """`value` as a float, or an `UnsafeActionError` naming `key`: a string or a bool is not a joint target,
    even where `float()` would take it."""
    if not isinstance(value, numbers.Real) and hasattr(value, "item"):
        # A one-element array or tensor, as a policy's output may come; more elements are refused below.
        with contextlib.suppress(ValueError, RuntimeError):
            value = value.item()
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise UnsafeActionError(
            f"the action's `{key}` must be a number, got {type(value).__name__} {value!r}"
        )
    return float(value)


def parse_action(action: dict[str, float]) -> tuple[np.ndarray, float]:
    """The joints (6,) and end-effector value of a 7-key action, or an `UnsafeActionError`."""
    missing = [key for key in KEYS if key not in action]
    if missing:
        raise UnsafeActionError(f"the action lacks {missing}; a Lite 6 action has the keys {list(KEYS)}")
    # A key the arm does not have is a caller's mistake (a misspelt or another robot's action), never
    # something to drop silently while the rest moves the arm.
    unknown = [key for key in action if key not in KEYS]
    if unknown:
        raise UnsafeActionError(
            f"the action has keys {unknown} that are not the Lite 6 follower's action features {list(KEYS)}"
        )
    values = np.array([_number(key, action[key]) for key in KEYS], dtype=np.float64)
    if not np.isfinite(values).all():
        bad = [key for key, value in zip(KEYS, values, strict=True) if not np.isfinite(value)]
        raise UnsafeActionError(
            f"the action's {bad} are not finite: {dict(zip(KEYS, values.tolist(), strict=True))}"
        )
    joints, end_effector = values[:6], float(values[6])
    hard_lower, hard_upper = lower_upper()
    outside = (joints < hard_lower) | (joints > hard_upper)
    if outside.any():
        bad = {JOINTS[i]: float(joints[i]) for i in np.flatnonzero(outside)}
        raise UnsafeActionError(
            f"joint targets {bad} (radians) are outside the Lite 6's limits "
            f"{dict(zip(JOINTS, JOINT_LIMITS, strict=True))}"
        )
    if not END_EFFECTOR_RANGE[0] <= end_effector <= END_EFFECTOR_RANGE[1]:
        raise UnsafeActionError(
            f"`{KEYS[6]}` must be within {list(END_EFFECTOR_RANGE)} (0 open, 1 closed, thresholded at 0.5), "
            f"got {end_effector}"
        )
    return joints, end_effector


def safe_target(joints: np.ndarray, present: np.ndarray, limits: SafetyLimits) -> np.ndarray:
    """Clip joint targets (6,) into the workspace limits, then to `max_step` from `present` (6,)."""
    target = np.clip(joints, limits.lower, limits.upper)
    if limits.max_step is not None:
        target = np.clip(target, present - limits.max_step, present + limits.max_step)
    if not np.allclose(target, joints, atol=1e-6):
        logger.debug("Lite 6 joint targets clipped from %s to %s", joints.round(4), target.round(4))
    return target
