"""Load-balance metrics of expert usage, as defined in the MEAT paper's Appendix A (eq. 12-17)."""

import numpy as np

EPS = 1e-12


def balance_metrics(usage) -> dict[str, float]:
    """Balance figures of one layer's expert usage.

    Args:
        usage: (N,) non-negative expert usage: top-K counts or fractions (normalized here to sum to 1, which
            is the top-K usage u of eq. 12).

    Returns:
        normalized_entropy (eq. 13, 1 = uniform, 0 = one expert), effective_experts (eq. 14, 1..N),
        kl_to_uniform (eq. 15), cv (eq. 16, population std / mean), gini (eq. 17, 0 = equal).
        The paper prints eq. 17's numerator as "... - N + 1"; the Gini coefficient (0 for equal usage) needs
        "- (N + 1)", which is what this computes.
    """
    u = np.asarray(usage, dtype=np.float64).ravel()
    if u.size == 0 or np.any(u < 0) or u.sum() <= 0:
        raise ValueError(
            f"usage must be a non-empty vector of non-negative values with a positive sum, got {u}"
        )
    u = u / u.sum()
    n = u.size
    entropy = float(-(u * np.log(u + EPS)).sum())
    sorted_u = np.sort(u)
    ranks = np.arange(1, n + 1)
    return {
        "normalized_entropy": entropy / np.log(n) if n > 1 else 1.0,
        "effective_experts": float(np.exp(entropy)),
        "kl_to_uniform": float((u * np.log((u + EPS) * n)).sum()),
        "cv": float(u.std() / u.mean()),
        "gini": float((2 * (ranks * sorted_u).sum() - (n + 1) * sorted_u.sum()) / (n * sorted_u.sum())),
    }
