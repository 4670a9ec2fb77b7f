"""Every Appendix A / Table 3 routing figure per layer of recorded routing, and their model mean."""

import numpy as np

from lerobot_meat.routing.metrics import layer_statistics, model_mean, normalized_features
from lerobot_meat.routing.phase_usage import phase_name
from lerobot_meat.routing.records import RoutingRecords, short_layer_name

DEFAULT_K = 5


def phase_label(records: RoutingRecords, phase: int) -> str:
    """The name of an integer phase label ("unknown" for -1)."""
    return "unknown" if phase < 0 else phase_name(records.phase_names, phase)


def record_features(records: RoutingRecords) -> np.ndarray:
    """x_r of Appendix A: z-scored [robot state, predicted action, rollout progress], (R, F)."""
    return normalized_features(records.state, records.action, records.progress)


def analyze(records: RoutingRecords, k: int = DEFAULT_K) -> dict:
    """Per-layer Appendix A / Table 3 statistics and their model mean.

    Args:
        records: from `RoutingRecorder.records()`.
        k: nearest neighbours for eq. 19/23.

    Returns:
        {"layers": {name: stats}, "mean": model-level means, "representative_layers": names kept by
        Appendix B's rule, "excluded_saturated": names dropped by it, "n_records", "n_experts", "top_k", "k"}.
        Each layer's stats are `layer_statistics` plus top1_usage, mean_prob and n_tokens from the
        token-level aggregates and n_records.
    """
    n_records = records.n_records
    features = record_features(records) if n_records else None
    # Switch rate needs records in time order within each episode.
    order = np.lexsort((records.step, records.episode))
    has_phase = bool((records.phase >= 0).any())
    per_layer: dict[str, dict] = {}
    for li, name in enumerate(records.layers):
        v = records.top1_fraction[order, li].astype(np.float64)
        valid = np.isfinite(v).all(axis=1)
        agg = records.aggregates[name]
        stats = layer_statistics(
            agg.topk_counts,
            v[valid],
            features=None if features is None else features[order][valid],
            phases=records.phase[order][valid] if has_phase else None,
            episodes=records.episode[order][valid],
            k=k,
        )
        stats["top1_usage"] = (agg.top1_counts / max(agg.top1_counts.sum(), 1)).tolist()
        stats["mean_prob"] = (agg.prob_sum / max(agg.n_tokens, 1)).tolist()
        stats["n_tokens"] = int(agg.n_tokens)
        stats["n_records"] = int(valid.sum())
        stats["name"] = short_layer_name(name)
        per_layer[name] = stats
    representative = [name for name, stats in per_layer.items() if not stats["saturated"]]
    return {
        "layers": per_layer,
        "mean": model_mean(per_layer),
        "representative_layers": representative,
        "excluded_saturated": [name for name in per_layer if name not in representative],
        "n_records": int(n_records),
        "n_experts": records.n_experts,
        "top_k": records.top_k,
        "k": k,
    }
