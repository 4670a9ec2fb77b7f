"""`lerobot_meat.routing.metrics` (paper Appendix A, Table 3, Appendix B) against hand computations, the
paper's own per-layer rows (Tables 6/7) and independent numpy computations of NN, NMI and PCA."""

import itertools
import math

import numpy as np
import pytest

from lerobot_meat.routing import metrics
from lerobot_meat.routing.metrics import balance_metrics

LN4 = math.log(4)


# --- eq. 12 --------------------------------------------------------------------------------------------
def test_topk_usage_counts_every_selected_slot_and_skips_masked_tokens():
    indices = np.array([[0, 1], [0, 2], [1, 0]])
    np.testing.assert_allclose(metrics.topk_usage(indices, 4), [3 / 6, 2 / 6, 1 / 6, 0])
    np.testing.assert_allclose(
        metrics.topk_usage(indices, 4, token_mask=[True, True, False]), [2 / 4, 1 / 4, 1 / 4, 0]
    )
    assert metrics.topk_usage(indices, 4).sum() == pytest.approx(1.0)


# --- eq. 13-17 -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "usage, expected",
    [
        # perfectly uniform
        (
            [1, 1, 1, 1],
            dict(normalized_entropy=1.0, effective_experts=4.0, kl_to_uniform=0.0, cv=0.0, gini=0.0),
        ),
        # one expert takes everything: H = 0, E = 1, KL = log N, CV = sqrt(N - 1), Gini = (N - 1) / N
        (
            [0, 0, 7, 0],
            dict(
                normalized_entropy=0.0, effective_experts=1.0, kl_to_uniform=LN4, cv=math.sqrt(3), gini=0.75
            ),
        ),
        # an expert never used: u = (1/2, 1/4, 1/4, 0): H = 1.5 ln 2, KL = ln 4 - H
        (
            [0.5, 0.25, 0.25, 0.0],
            dict(
                normalized_entropy=1.5 * math.log(2) / LN4,
                effective_experts=2**1.5,
                kl_to_uniform=0.5 * math.log(2),
                cv=math.sqrt(0.03125) / 0.25,
                gini=0.375,
            ),
        ),
    ],
    ids=["uniform", "one-expert", "unused-expert"],
)
def test_balance_metrics_hand_computed(usage, expected):
    got = balance_metrics(usage)
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, abs=1e-9), key


def test_balance_metrics_counts_equal_fractions_and_gini_equals_mean_absolute_difference():
    rng = np.random.default_rng(0)
    for _ in range(20):
        counts = rng.integers(0, 50, size=int(rng.integers(2, 9))).astype(float)
        counts[0] += 1
        a, b = balance_metrics(counts), balance_metrics(counts / counts.sum())
        assert a == pytest.approx(b)
        u = counts / counts.sum()
        # Independent Gini: sum_ij |u_i - u_j| / (2 N^2 mean(u)).
        gini = np.abs(u[:, None] - u[None, :]).sum() / (2 * len(u) ** 2 * u.mean())
        assert a["gini"] == pytest.approx(gini, abs=1e-12)
        # KL to uniform is log N minus the entropy: KL = log N * (1 - H_norm).
        assert a["kl_to_uniform"] == pytest.approx(math.log(len(u)) * (1 - a["normalized_entropy"]), abs=1e-9)


@pytest.mark.parametrize("bad", [[], [0, 0], [1, -1, 2]])
def test_balance_metrics_rejects_invalid_usage(bad):
    with pytest.raises(ValueError):
        balance_metrics(bad)


# --- the paper's own rows (Tables 6 and 7) -------------------------------------------------------------
# (usage % E0..E3, printed entropy, printed effective experts)
PAPER_LAYER_ROWS = {
    "T6 Enc. 0": ([24.3, 33.2, 20.5, 22.0], 0.987, 3.927),
    "T6 Enc. 1": ([22.9, 28.0, 28.8, 20.3], 0.993, 3.960),
    "T6 Dec. 0": ([35.4, 49.6, 12.0, 3.1], 0.776, 2.933),
    "T6 Dec. 6": ([35.1, 8.8, 40.1, 16.1], 0.895, 3.458),
    "T7 Enc. 1": ([24.9, 24.1, 32.3, 18.7], 0.986, 3.925),
    "T7 Enc. 3": ([32.2, 29.9, 24.4, 13.4], 0.966, 3.818),
    "T7 Dec. 0": ([37.5, 50.0, 11.7, 0.8], 0.724, 2.729),
    "T7 Dec. 6": ([29.5, 38.1, 23.4, 9.0], 0.926, 3.610),
}


def usages_within_rounding(printed, half_unit: float = 0.05) -> list[np.ndarray]:
    """Extreme points of {u : |u_i - printed_i| <= 0.05, sum u = 100} plus its entropy maximizer.

    Entropy is concave, so over this polytope its minimum is at a vertex (N-1 coordinates at a bound, the
    last fixed by the sum) and its maximum is u_i = clip(c, lo_i, hi_i) with c set by the sum (KKT).
    """
    p = np.asarray(printed, dtype=float)
    lo, hi = p - half_unit, p + half_unit
    points = []
    for free in range(len(p)):
        others = [i for i in range(len(p)) if i != free]
        for bounds in itertools.product(*[(lo[i], hi[i]) for i in others]):
            u = np.zeros(len(p))
            u[others] = bounds
            u[free] = 100 - sum(bounds)
            if lo[free] - 1e-9 <= u[free] <= hi[free] + 1e-9:
                points.append(u)
    low_c, high_c = 0.0, 100.0
    for _ in range(200):
        c = (low_c + high_c) / 2
        low_c, high_c = (c, high_c) if np.clip(c, lo, hi).sum() < 100 else (low_c, c)
    points.append(np.clip(c, lo, hi))
    assert points, "printed usages cannot sum to 100 within their rounding"
    return points


@pytest.mark.parametrize("row", sorted(PAPER_LAYER_ROWS))
def test_paper_layer_rows_entropy_and_effective_experts(row):
    """Usage printed to 0.1% leaves the true usage in a small box; the printed entropy (3 decimals) and
    effective experts (3 decimals) must be reachable from some usage in that box."""
    usage, entropy, effective = PAPER_LAYER_ROWS[row]
    # Straight from the printed (rounded) usage the values agree to within 0.002 / 0.005 ...
    direct = balance_metrics(usage)
    assert direct["normalized_entropy"] == pytest.approx(entropy, abs=2e-3)
    assert direct["effective_experts"] == pytest.approx(effective, abs=5e-3)
    # ... and exactly to the printed rounding once the usage percentages' own rounding is allowed for.
    values = [balance_metrics(u) for u in usages_within_rounding(usage)]
    h = [v["normalized_entropy"] for v in values]
    e = [v["effective_experts"] for v in values]
    assert min(h) - 5e-4 <= entropy <= max(h) + 5e-4
    assert min(e) - 5e-4 <= effective <= max(e) + 5e-4


def test_paper_mean_rows_are_means_of_per_layer_values_not_metrics_of_the_mean_usage():
    """Tables 6/7's Mean rows (entropy 0.800 / 0.870) cannot come from their mean usage: entropy is concave,
    so H(mean usage) >= mean H(usage), and their mean usage is almost uniform."""
    for usage, mean_entropy in (([25.8, 23.2, 29.0, 22.1], 0.800), ([25.1, 28.1, 25.5, 21.4], 0.870)):
        assert balance_metrics(usage)["normalized_entropy"] > mean_entropy + 0.1
    rng = np.random.default_rng(1)
    layers = rng.dirichlet(np.ones(4) * 0.7, size=11)
    per_layer = [balance_metrics(u) for u in layers]
    mean = metrics.model_mean(per_layer, ["normalized_entropy"])
    assert mean["normalized_entropy"] <= balance_metrics(layers.mean(0))["normalized_entropy"]


def test_paper_table3_meat_rows_satisfy_kl_equals_log_n_times_one_minus_entropy():
    """Per layer KL = log N (1 - H_norm) exactly, so it holds for the means too; Table 3's MEAT rows obey it
    to their rounding (docs/routing.md notes that the aux-free rows do not)."""
    for entropy, kl in ((0.800, 0.278), (0.870, 0.180)):
        low, high = LN4 * (1 - (entropy + 5e-4)), LN4 * (1 - (entropy - 5e-4))
        assert low - 5e-4 <= kl <= high + 5e-4


# --- eq. 18-23 -----------------------------------------------------------------------------------------
def brute_force_neighbors(x: np.ndarray, k: int) -> np.ndarray:
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return np.argsort(d, axis=1)[:, :k]


def test_nearest_neighbors_match_a_brute_force_search_and_exclude_self():
    x = np.random.default_rng(0).standard_normal((40, 5))
    got = metrics.nearest_neighbors(x, 6)
    np.testing.assert_array_equal(got, brute_force_neighbors(x, 6))
    assert not (got == np.arange(40)[:, None]).any()


def test_nearest_neighbors_with_fewer_records_than_k():
    x = np.array([[0.0], [1.0], [3.0]])
    got = metrics.nearest_neighbors(x, 10)
    assert got.shape == (3, 2)
    np.testing.assert_array_equal(got, [[1, 2], [0, 2], [1, 0]])
    one = metrics.nearest_neighbors(x[:1], 5)
    assert one.shape == (1, 0)
    assert math.isnan(metrics.nn_agreement([0], one))
    assert math.isnan(metrics.nn_usage_cosine([[1.0, 0.0]], one))


def test_similarity_metrics_hand_computed():
    # 1-D features; nearest neighbours: 0<->1, 10<->11, 12.5->11. Dominant experts 0, 0, 1, 1, 2.
    features = np.array([[0.0], [1.0], [10.0], [11.0], [12.5]])
    v = np.array([[0.9, 0.1, 0], [0.6, 0.4, 0], [0.2, 0.8, 0], [0, 1.0, 0], [0, 0.3, 0.7]])
    got = metrics.similarity_metrics(features, v, k=1)
    assert got["k"] == 1
    assert got["nn_agreement"] == pytest.approx(4 / 5)  # only record 4 (E2) disagrees with its neighbour (E1)
    assert got["random_agreement"] == pytest.approx(0.4**2 + 0.4**2 + 0.2**2)
    assert got["lift"] == pytest.approx(0.8 - 0.36)

    def cos(a, b):
        return a @ b / (np.linalg.norm(a) * np.linalg.norm(b))

    pairs = [(0, 1), (1, 0), (2, 3), (3, 2), (4, 3)]
    assert got["nn_cosine"] == pytest.approx(np.mean([cos(v[a], v[b]) for a, b in pairs]))


def test_dominant_expert_ties_go_to_the_lowest_index():
    np.testing.assert_array_equal(metrics.dominant_experts([[0.5, 0.5, 0], [0, 0.4, 0.6]]), [0, 2])


def test_random_agreement_edge_cases():
    assert metrics.random_agreement([2, 2, 2], 4) == 1.0  # one expert dominates every record
    assert metrics.random_agreement([0, 1, 2, 3], 4) == pytest.approx(0.25)  # uniform: 1/N
    assert math.isnan(metrics.random_agreement([], 4))


def test_nn_usage_cosine_hand_computed():
    v = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    neighbors = np.array([[2], [2], [0]])
    assert metrics.nn_usage_cosine(v, neighbors) == pytest.approx(1 / math.sqrt(2))


def test_normalized_features_zscore_every_column():
    state = np.array([[1.0, 5.0], [3.0, 5.0], [5.0, 5.0]])
    progress = np.array([0.0, 0.5, 1.0])
    x = metrics.normalized_features(state, None, progress)
    assert x.shape == (3, 3)
    np.testing.assert_allclose(x[:, 0], [-math.sqrt(1.5), 0, math.sqrt(1.5)])
    np.testing.assert_allclose(x[:, 1], 0)  # a constant column carries no distance
    np.testing.assert_allclose(x[:, 2], x[:, 0])


# --- Table 3: Phase NMI and Switch ---------------------------------------------------------------------
def independent_nmi(a: np.ndarray, b: np.ndarray) -> float:
    """MI / mean(H(a), H(b)) from the contingency table, natural logs."""
    _, ia = np.unique(a, return_inverse=True)
    _, ib = np.unique(b, return_inverse=True)
    joint = np.zeros((ia.max() + 1, ib.max() + 1))
    np.add.at(joint, (ia, ib), 1)
    joint /= joint.sum()
    pa, pb = joint.sum(1), joint.sum(0)
    nz = joint > 0
    mi = (joint[nz] * np.log(joint[nz] / np.outer(pa, pb)[nz])).sum()
    ha, hb = -(pa * np.log(pa)).sum(), -(pb * np.log(pb)).sum()
    return mi / ((ha + hb) / 2)


def test_phase_nmi_matches_an_independent_computation():
    rng = np.random.default_rng(0)
    for _ in range(10):
        phases = rng.integers(0, 5, 200)
        dominant = np.where(rng.random(200) < 0.6, phases % 4, rng.integers(0, 4, 200))
        assert metrics.phase_nmi(dominant, phases) == pytest.approx(
            independent_nmi(dominant, phases), abs=1e-9
        )


def test_phase_nmi_edge_cases():
    assert metrics.phase_nmi([3, 3, 1, 1, 0], [0, 0, 1, 1, 2]) == pytest.approx(1.0)  # a relabelling
    assert metrics.phase_nmi([0, 1, 0, 1], [0, 0, 1, 1]) == pytest.approx(0.0)  # independent
    assert metrics.phase_nmi([2, 2, 2, 2], [0, 0, 1, 1]) == pytest.approx(0.0)  # one expert takes all
    assert math.isnan(metrics.phase_nmi([0, 1, 2], [1, 1, 1]))  # one phase: nothing to measure
    # Unknown phases (-1) are left out: what remains is a perfect relabelling.
    assert metrics.phase_nmi([0, 1, 0, 1, 3], [2, 3, 2, 3, -1]) == pytest.approx(1.0)


def test_switch_rate_counts_changes_within_episodes_only():
    dominant = [0, 0, 1, 1, 1, 2, 2]
    episodes = [0, 0, 0, 0, 0, 1, 1]
    assert metrics.switch_rate(dominant, episodes) == pytest.approx(1 / 5)  # 0->1 once; 1->2 crosses episodes
    assert metrics.switch_rate([0, 1, 0, 1], [0, 0, 0, 0]) == pytest.approx(1.0)
    assert math.isnan(metrics.switch_rate([0, 1], [0, 1]))


# --- Appendix B and layer_statistics -------------------------------------------------------------------
def test_saturated_layer_rule_and_layer_statistics():
    features = np.random.default_rng(0).standard_normal((12, 3))
    all_on_e1 = np.tile([0.1, 0.8, 0.1, 0.0], (12, 1))
    stats = metrics.layer_statistics([0, 12, 12, 0], all_on_e1, features, np.repeat([0, 1], 6), k=3)
    assert stats["nn_agreement"] == 1.0 and stats["random_agreement"] == 1.0
    assert stats["saturated"] and stats["switch_rate"] == 0.0 and stats["phase_nmi"] == 0.0
    assert stats["usage"] == [0, 0.5, 0.5, 0]
    assert stats["effective_experts"] == pytest.approx(2.0)
    # Perfect agreement alone is not saturation: two experts, each dominating one cluster.
    two = np.array([[1.0, 0, 0, 0]] * 6 + [[0, 1.0, 0, 0]] * 6)
    clusters = np.concatenate([np.zeros((6, 1)), np.full((6, 1), 100.0)]) + features[:, :1] * 0.01
    stats = metrics.layer_statistics([6, 6, 0, 0], two, clusters, k=3)
    assert stats["nn_agreement"] == 1.0 and stats["random_agreement"] == 0.5 and not stats["saturated"]
    assert not metrics.is_saturated(1.0, 0.999)


def test_model_mean_averages_layers_and_skips_nan():
    layers = {
        "a": {"usage": [1, 0], "lift": 0.2, "phase_nmi": float("nan")},
        "b": {"usage": [0, 1], "lift": 0.4},
    }
    mean = metrics.model_mean(layers, ["lift", "phase_nmi"])
    assert mean["lift"] == pytest.approx(0.3)
    assert math.isnan(mean["phase_nmi"])
    assert mean["usage"] == [0.5, 0.5]


# --- Fig. 10: PCA --------------------------------------------------------------------------------------
def test_pca_projection_matches_numpy_svd_up_to_sign():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((60, 8)) @ rng.standard_normal((8, 8)) + 3.0
    projected, ratio = metrics.pca_projection(x, 2)
    centred = x - x.mean(0)
    u, s, _ = np.linalg.svd(centred, full_matrices=False)
    expected = u[:, :2] * s[:2]
    for c in range(2):
        sign = np.sign(projected[:, c] @ expected[:, c])
        np.testing.assert_allclose(projected[:, c], sign * expected[:, c], atol=1e-8)
    np.testing.assert_allclose(ratio, s[:2] ** 2 / (s**2).sum())
