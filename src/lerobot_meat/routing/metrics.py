"""Expert-routing metrics of the MEAT paper: Appendix A (eq. 12-23), Table 3 and Appendix B's exclusion rule.

Everything here is a pure function of numpy arrays, so it can be tested against hand computations and reused
on routing collected any way. Shapes use N = experts, K = experts per token, T = tokens, R = routing records
(one record = one policy inference for one rollout step), L = MoE layers, k = nearest neighbours.

Deviations from the paper's text, all documented in docs/routing.md:
- eq. 17 prints the Gini numerator as "... - N + 1"; the Gini coefficient (0 for equal usage) needs
  "- (N + 1)".
- eq. 19 / 23 do not say whether a record is its own neighbour; it is not (it would inflate agreement).
- With fewer than k + 1 records, k is reduced to R - 1; with fewer than 2 records the NN figures are NaN.
- Phase NMI is NaN when fewer than two phases occur (phase dependence cannot be measured then).
"""

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

# scikit-learn is imported inside the functions that use it, so that loading recorded routing or computing
# the balance figures does not pay for it.

EPS = 1e-12
BALANCE_KEYS = ("normalized_entropy", "effective_experts", "kl_to_uniform", "cv", "gini")
# Keys of the per-layer dicts whose model-level value is the mean over layers (how Tables 3/6/7 read).
LAYER_METRIC_KEYS = (
    "normalized_entropy",
    "effective_experts",
    "kl_to_uniform",
    "cv",
    "gini",
    "nn_agreement",
    "random_agreement",
    "lift",
    "nn_cosine",
    "phase_nmi",
    "switch_rate",
)


def topk_usage(expert_indices, n_experts: int, token_mask=None) -> np.ndarray:
    """Top-K usage u_n of eq. 12: the share of (token, slot) assignments that go to expert n.

    Args:
        expert_indices: (T, K) integer experts selected per token.
        n_experts: N.
        token_mask: optional (T,) bool, True for tokens to count (padded tokens are excluded).

    Returns:
        (N,) float64 summing to 1 (all zeros when no token is counted).
    """
    indices = np.asarray(expert_indices)
    if indices.ndim != 2:
        raise ValueError(f"expert_indices must be (T, K), got shape {indices.shape}")
    if token_mask is not None:
        indices = indices[np.asarray(token_mask, dtype=bool)]
    counts = np.bincount(indices.ravel(), minlength=n_experts).astype(np.float64)
    total = counts.sum()
    return counts / total if total > 0 else counts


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


def dominant_experts(top1_fractions) -> np.ndarray:
    """d_r = argmax_n v_{r,n} (eq. 18); ties go to the lowest expert index (numpy's argmax).

    Args:
        top1_fractions: (R, N) top-1 expert-token fraction v_r of each record.

    Returns:
        (R,) int64.
    """
    v = np.asarray(top1_fractions, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"top1_fractions must be (R, N), got shape {v.shape}")
    return v.argmax(axis=1).astype(np.int64)


def normalized_features(*blocks) -> np.ndarray:
    """The policy-state features x_r of Appendix A: blocks concatenated, every column z-scored.

    Args:
        blocks: arrays with R rows each, e.g. robot state (R, Ds), predicted action (R, Da), progress (R,).

    Returns:
        (R, sum of widths) float64 with zero mean and unit variance per column; constant columns become 0
        (scikit-learn's StandardScaler leaves their scale at 1), so they do not affect distances.
    """
    from sklearn.preprocessing import StandardScaler

    columns = [np.asarray(b, dtype=np.float64).reshape(len(b), -1) for b in blocks if b is not None]
    if not columns:
        raise ValueError("normalized_features needs at least one block")
    stacked = np.concatenate(columns, axis=1)
    return StandardScaler().fit_transform(stacked)


def nearest_neighbors(features, k: int) -> np.ndarray:
    """Indices of the k nearest other records of each record (Euclidean), with scikit-learn.

    Args:
        features: (R, F) normalized features.
        k: neighbours wanted; reduced to R - 1 when there are fewer records.

    Returns:
        (R, min(k, R - 1)) int64, nearest first; a record is never its own neighbour. (R, 0) when R < 2.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    x = np.asarray(features, dtype=np.float64)
    n_records = x.shape[0]
    k_eff = min(int(k), n_records - 1)
    if k_eff < 1:
        return np.zeros((n_records, 0), dtype=np.int64)
    from sklearn.neighbors import NearestNeighbors

    index = NearestNeighbors(n_neighbors=k_eff).fit(x)
    # Querying without X returns the neighbours of each indexed point excluding the point itself.
    return index.kneighbors(return_distance=False).astype(np.int64)


def nn_agreement(dominant, neighbors) -> float:
    """A_NN of eq. 19: share of (record, neighbour) pairs with the same dominant expert.

    Args:
        dominant: (R,) dominant expert d_r.
        neighbors: (R, k) neighbour indices from `nearest_neighbors`.

    Returns:
        A value in [0, 1], NaN when there are no neighbours.
    """
    d = np.asarray(dominant)
    nb = np.asarray(neighbors)
    if nb.size == 0:
        return float("nan")
    return float((d[nb] == d[:, None]).mean())


def random_agreement(dominant, n_experts: int) -> float:
    """A_rand of eq. 20-21: sum_n pi_n^2 with pi the marginal distribution of dominant experts.

    Args:
        dominant: (R,) dominant expert d_r.
        n_experts: N.

    Returns:
        A value in [1/N, 1]; NaN for no records.
    """
    d = np.asarray(dominant, dtype=np.int64)
    if d.size == 0:
        return float("nan")
    pi = np.bincount(d, minlength=n_experts) / d.size
    return float((pi**2).sum())


def nn_usage_cosine(top1_fractions, neighbors) -> float:
    """C_NN of eq. 23: mean cosine similarity between a record's top-1 usage vector and its neighbours'.

    Args:
        top1_fractions: (R, N) v_r.
        neighbors: (R, k) neighbour indices.

    Returns:
        A value in [0, 1] for non-negative v, NaN when there are no neighbours.
    """
    v = np.asarray(top1_fractions, dtype=np.float64)
    nb = np.asarray(neighbors)
    if nb.size == 0:
        return float("nan")
    norms = np.linalg.norm(v, axis=1)
    dots = np.einsum("rn,rkn->rk", v, v[nb])
    return float((dots / (norms[:, None] * norms[nb] + EPS)).mean())


def similarity_metrics(features, top1_fractions, k: int) -> dict[str, float]:
    """Similar-input consistency of one layer: eq. 18-23.

    Args:
        features: (R, F) normalized policy-state features x_r.
        top1_fractions: (R, N) v_r.
        k: nearest neighbours per record.

    Returns:
        nn_agreement (19), random_agreement (21), lift (22) = nn_agreement - random_agreement, nn_cosine (23),
        and k (the number of neighbours actually used).
    """
    v = np.asarray(top1_fractions, dtype=np.float64)
    dominant = dominant_experts(v)
    neighbors = nearest_neighbors(features, k)
    agreement = nn_agreement(dominant, neighbors)
    baseline = random_agreement(dominant, v.shape[1])
    return {
        "nn_agreement": agreement,
        "random_agreement": baseline,
        "lift": agreement - baseline,
        "nn_cosine": nn_usage_cosine(v, neighbors),
        "k": int(neighbors.shape[1]),
    }


def phase_nmi(dominant, phases) -> float:
    """Table 3's Phase NMI: normalized mutual information between dominant expert and phase label.

    scikit-learn's `normalized_mutual_info_score` with its default arithmetic-mean normalization,
    MI / ((H(expert) + H(phase)) / 2). Records whose phase is negative (unknown) are left out.

    Args:
        dominant: (R,) dominant expert per record.
        phases: (R,) integer phase label per record (-1 = unknown).

    Returns:
        A value in [0, 1]; NaN when fewer than two distinct phases are known.
    """
    from sklearn.metrics import normalized_mutual_info_score

    d = np.asarray(dominant)
    p = np.asarray(phases)
    known = p >= 0
    if np.unique(p[known]).size < 2:
        return float("nan")
    return float(normalized_mutual_info_score(p[known], d[known]))


def switch_rate(dominant, episodes) -> float:
    """Table 3's Switch: share of consecutive records of the same episode whose dominant expert changes.

    Args:
        dominant: (R,) dominant expert per record, in time order within each episode.
        episodes: (R,) episode id per record; pairs across an episode boundary are not counted.

    Returns:
        A value in [0, 1]; NaN when no episode has two records.
    """
    d = np.asarray(dominant)
    e = np.asarray(episodes)
    same_episode = e[1:] == e[:-1]
    if not same_episode.any():
        return float("nan")
    return float((d[1:] != d[:-1])[same_episode].mean())


def is_saturated(nn_agreement_value: float, random_agreement_value: float, tol: float = 1e-9) -> bool:
    """Appendix B: a layer with both 100% NN agreement and 100% random baseline is saturated.

    Such a layer sends every record to the same dominant expert (deterministic dominant routing), so its
    agreement says nothing about similarity-sensitive consistency; it is left out of representative tables.
    """
    return bool(nn_agreement_value >= 1 - tol and random_agreement_value >= 1 - tol)


def layer_statistics(
    topk_counts,
    top1_fractions,
    features=None,
    phases=None,
    episodes=None,
    k: int = 5,
) -> dict[str, float]:
    """Every Appendix A / Table 3 figure of one MoE layer.

    Args:
        topk_counts: (N,) top-K assignment counts over all routed tokens of the layer (eq. 12's numerator).
        top1_fractions: (R, N) v_r per record.
        features: (R, F) normalized features x_r; without them the NN figures are NaN.
        phases: (R,) phase labels (-1 unknown) or None.
        episodes: (R,) episode ids for the switch rate (None: all records are one episode).
        k: nearest neighbours.

    Returns:
        usage (list of N floats), the `balance_metrics` keys, the `similarity_metrics` keys, phase_nmi,
        switch_rate and saturated (Appendix B).
    """
    counts = np.asarray(topk_counts, dtype=np.float64)
    v = np.asarray(top1_fractions, dtype=np.float64)
    out: dict = {"usage": (counts / counts.sum()).tolist() if counts.sum() > 0 else counts.tolist()}
    if counts.sum() > 0:
        out.update(balance_metrics(counts))
    else:
        out.update(dict.fromkeys(BALANCE_KEYS, float("nan")))
    dominant = dominant_experts(v) if len(v) else np.zeros(0, dtype=np.int64)
    if features is not None and len(v):
        out.update(similarity_metrics(features, v, k))
    else:
        out.update(
            nn_agreement=np.nan,
            random_agreement=random_agreement(dominant, counts.size),
            lift=np.nan,
            nn_cosine=np.nan,
            k=0,
        )
    out["phase_nmi"] = phase_nmi(dominant, phases) if phases is not None else float("nan")
    ep = np.zeros(len(dominant), dtype=np.int64) if episodes is None else episodes
    out["switch_rate"] = switch_rate(dominant, ep) if len(dominant) else float("nan")
    out["saturated"] = is_saturated(out["nn_agreement"], out["random_agreement"])
    return out


def model_mean(per_layer: Mapping[str, Mapping] | Sequence[Mapping], keys: Iterable[str] = LAYER_METRIC_KEYS):
    """Model-level figures as the mean of per-layer values (how Table 3 and the "Mean" rows read).

    Args:
        per_layer: per-layer dicts (or a name -> dict mapping) from `layer_statistics`.
        keys: which figures to average; NaN layers are skipped, all-NaN gives NaN.

    Returns:
        dict key -> mean, plus "usage" (the mean usage vector, as in the Mean rows of Tables 6/7).
    """
    layers = list(per_layer.values()) if isinstance(per_layer, Mapping) else list(per_layer)
    out: dict = {}
    for key in keys:
        values = np.array([layer[key] for layer in layers if key in layer], dtype=np.float64)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
    if layers and all("usage" in layer for layer in layers):
        out["usage"] = np.mean([layer["usage"] for layer in layers], axis=0).tolist()
    return out


def pca_projection(hidden_states, n_components: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Project hidden states before routing onto their first principal components (Fig. 10).

    Args:
        hidden_states: (M, D) token representations entering one router.
        n_components: 2 for the figure.

    Returns:
        (M, n_components) projection and (n_components,) explained variance ratio, from scikit-learn's PCA
        (centred, not whitened; each component's sign is scikit-learn's deterministic choice).
    """
    from sklearn.decomposition import PCA

    x = np.asarray(hidden_states, dtype=np.float64)
    n = min(n_components, x.shape[0], x.shape[1])
    pca = PCA(n_components=n, svd_solver="full")
    projected = pca.fit_transform(x)
    return projected, pca.explained_variance_ratio_
