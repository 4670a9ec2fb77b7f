"""Phase labels from the gripper's grasp cycles, for datasets without a phase column (a robot's recordings).

A pick-and-place demonstration alternates between reaching for an object with the gripper open and holding
it closed until it is released at the goal: frame t's phase is the number of open/close switches up to t,
named `reach_1`, `hold_1`, `reach_2`, `hold_2`, ... So the Chopsticks demonstrations (one grasp per rod) get
reach/hold phases for each rod, then `reach_3` for the time after the second release.
"""

import numpy as np

GRIPPER_KEY = "gripper.pos"


def gripper_cycle_phases(closure: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """The grasp-cycle phase of every frame of one episode.

    Args:
        closure: (T,) the gripper's closure per frame, 0 open and 1 closed (`gripper.pos`).
        threshold: above it the gripper counts as closed.

    Returns:
        (T,) int64: 0 until the first closing, then one more from each switch between open and closed on.
    """
    closed = np.asarray(closure, dtype=float).reshape(-1) > threshold
    switches = np.concatenate([[closed[0]] if closed.size else [], closed[1:] != closed[:-1]])
    return np.cumsum(switches).astype(np.int64)


def gripper_cycle_names(n_phases: int) -> list[str]:
    """The names of phases 0..n_phases-1: reach_1, hold_1, reach_2, ..."""
    return [f"{'hold' if phase % 2 else 'reach'}_{phase // 2 + 1}" for phase in range(n_phases)]


def gripper_index(state_names: list[str] | None) -> int:
    """Where `gripper.pos` sits in `observation.state`.

    Raises:
        ValueError: naming `observation.state` and its names when none is `gripper.pos`.
    """
    if not state_names or GRIPPER_KEY not in state_names:
        raise ValueError(
            f"gripper phases need a {GRIPPER_KEY!r} entry in observation.state's names, got {state_names}"
        )
    return state_names.index(GRIPPER_KEY)
