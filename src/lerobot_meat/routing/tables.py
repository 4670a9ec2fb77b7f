"""The routing report's tables: Table 3's row of a model, Tables 6/7's per-layer rows, the records' rows."""

import numpy as np

from lerobot_meat.reporting import format_value, markdown_table
from lerobot_meat.routing.analysis import phase_label
from lerobot_meat.routing.metrics import LAYER_METRIC_KEYS, dominant_experts
from lerobot_meat.routing.records import RoutingRecords

TABLE3_COLUMNS = (
    ("Entropy ↑", "normalized_entropy", "{:.3f}"),
    ("Eff. exp. ↑", "effective_experts", "{:.3f}"),
    ("KL ↓", "kl_to_uniform", "{:.3f}"),
    ("NN agree ↑", "nn_agreement", "pct"),
    ("Phase NMI ↑", "phase_nmi", "{:.3f}"),
    ("Switch ↓", "switch_rate", "pct"),
)


def table3_rows(results: dict[str, dict]) -> list[dict]:
    """Table 3 rows (one per model label) of model-mean figures."""
    rows = []
    for label, result in results.items():
        mean = result["mean"]
        rows.append({"variant": label, **{key: mean[key] for _, key, _ in TABLE3_COLUMNS}})
    return rows


def task_name(source: dict) -> str:
    """What Table 3's first column names: the env task or the dataset."""
    return str(source.get("task") or source.get("repo_id") or "")


def table3_markdown(results: dict[str, dict], task: str = "") -> str:
    header = ["Task", "Variant"] + [name for name, _, _ in TABLE3_COLUMNS]
    rows = []
    for i, row in enumerate(table3_rows(results)):
        rows.append(
            [task if i == 0 else "", row["variant"]] + [format_value(row[k], s) for _, k, s in TABLE3_COLUMNS]
        )
    return markdown_table(header, rows)


def layer_rows(result: dict) -> list[dict]:
    """One row per layer (and a first "Mean" row) with every per-layer figure, usages in percent."""
    n = result["n_experts"]
    keys = LAYER_METRIC_KEYS
    rows = []
    mean = result["mean"]
    rows.append(
        {"layer": "Mean", "saturated": "", **{f"E{i}": 100 * mean["usage"][i] for i in range(n)}}
        | {key: mean[key] for key in keys}
    )
    for stats in result["layers"].values():
        rows.append(
            {"layer": stats["name"], "saturated": stats["saturated"]}
            | {f"E{i}": 100 * stats["usage"][i] for i in range(n)}
            | {key: stats[key] for key in keys}
        )
    return rows


def layers_markdown(result: dict, title: str = "") -> str:
    """Tables 6/7's layout (representative layers, Appendix B's exclusion) and a table of all figures."""
    n = result["n_experts"]
    header = ["Layer"] + [f"E{i}" for i in range(n)] + ["Entropy ↑", "Eff. exp. ↑", "NN agree ↑", "Lift ↑"]
    rows = []
    for row in layer_rows(result):
        if row["saturated"] is True:
            continue
        rows.append(
            [row["layer"]]
            + [f"{row[f'E{i}']:.1f}" for i in range(n)]
            + [
                format_value(row["normalized_entropy"], "{:.3f}"),
                format_value(row["effective_experts"], "{:.3f}"),
                format_value(None if row["nn_agreement"] is None else row["nn_agreement"] * 100, "{:.1f}"),
                format_value(row["lift"], "signed_pct"),
            ]
        )
    out = f"### {title or 'Layer-level routing statistics'} (Tables 6/7 layout)\n\n" + markdown_table(
        header, rows
    )
    excluded = [result["layers"][name]["name"] for name in result["excluded_saturated"]]
    out += (
        "\nExpert usage in % of top-K assignments (eq. 12); NN agree in %, Lift in percentage points. "
        "Mean = mean of the per-layer values over all layers. "
        + (
            "Excluded as saturated (100% NN agreement and 100% random baseline, Appendix B): "
            f"{', '.join(excluded)}."
            if excluded
            else "No layer is saturated (Appendix B's exclusion rule removes none)."
        )
        + "\n\n### All per-layer figures\n\n"
    )
    full_header = [
        "Layer",
        "Entropy",
        "Eff. exp.",
        "KL",
        "CV",
        "Gini",
        "NN agree",
        "Random",
        "Lift",
        "NN cos",
        "NMI",
        "Switch",
    ]
    full_rows = []
    for row in layer_rows(result):
        full_rows.append(
            [row["layer"] + (" (saturated)" if row["saturated"] is True else "")]
            + [
                format_value(row[key], "{:.3f}")
                for key in ("normalized_entropy", "effective_experts", "kl_to_uniform", "cv", "gini")
            ]
            + [format_value(row[key], "pct") for key in ("nn_agreement", "random_agreement")]
            + [
                format_value(row["lift"], "signed_pct"),
                format_value(row["nn_cosine"], "{:.3f}"),
                format_value(row["phase_nmi"], "{:.3f}"),
            ]
            + [format_value(row["switch_rate"], "pct")]
        )
    return out + markdown_table(full_header, full_rows)


def role_rows(records: RoutingRecords) -> list[dict]:
    """Expert usage per layer and token role (encoder: latent/state/env_state/image; decoder: position)."""
    rows = []
    n = records.n_experts
    for name in records.layers:
        agg = records.aggregates[name]
        for key, tokens in agg.role_tokens.items():
            role, position = key
            topk = agg.role_topk[key] / max(agg.role_topk[key].sum(), 1)
            top1 = agg.role_top1[key] / max(agg.role_top1[key].sum(), 1)
            rows.append(
                {
                    "layer": name,
                    "role": role,
                    "position": "" if position < 0 else position,
                    "n_tokens": tokens,
                }
                | {f"topk_E{i}": float(topk[i]) for i in range(n)}
                | {f"top1_E{i}": float(top1[i]) for i in range(n)}
            )
    return rows


def record_rows(records: RoutingRecords) -> list[dict]:
    """One row per routing record: alignment fields and the dominant expert of every layer."""
    dominant = {}
    for li, name in enumerate(records.layers):
        v = records.top1_fraction[:, li]
        d = np.full(records.n_records, -1)
        ok = np.isfinite(v).all(axis=1)
        if ok.any():
            d[ok] = dominant_experts(v[ok])
        dominant[name] = d
    rows = []
    for r in range(records.n_records):
        rows.append(
            {
                "record": r,
                "episode": int(records.episode[r]),
                "step": int(records.step[r]),
                "progress": float(records.progress[r]),
                "phase": int(records.phase[r]),
                "phase_name": phase_label(records, int(records.phase[r])),
                "reward": float(records.reward[r]),
            }
            | {f"dominant_{name}": int(d[r]) for name, d in dominant.items()}
        )
    return rows
