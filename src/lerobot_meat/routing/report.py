"""Turn recorded routing into the paper's routing report: Tables 3/6/7 and Figs. 6-10.

`write_report` writes, for one model, JSON + CSV of every table and figure (`routing.analysis`,
`routing.tables`, `routing.figures`), Markdown tables laid out like Table 3 and Tables 6/7, PNG figures and a
`report.md` that shows them; `write_comparison` puts several models side by side (Table 3's MEAT vs aux-free
layout and a joint Fig. 6).
"""

import json
from pathlib import Path

import numpy as np

from lerobot_meat.reporting import nan_free, write_csv, write_json
from lerobot_meat.routing.analysis import DEFAULT_K, analyze
from lerobot_meat.routing.figures import (
    fig6_data,
    fig7_data,
    fig8_data,
    fig10_data,
    plot_fig6,
    plot_fig7,
    plot_fig8,
    plot_fig10,
    sample_records,
)
from lerobot_meat.routing.phase_usage import phase_usage_rows, plot_phase_usage
from lerobot_meat.routing.records import RoutingRecords
from lerobot_meat.routing.tables import (
    layer_rows,
    layers_markdown,
    record_rows,
    role_rows,
    table3_markdown,
    table3_rows,
    task_name,
)


def default_layer(records: RoutingRecords) -> str:
    """The last decoder layer (the paper's Fig. 10 uses decoder layer 6 of 7), else the last layer."""
    decoders = [name for name in records.layers if name.startswith("decoder.")]
    return (decoders or records.layers)[-1]


def write_report(
    records: RoutingRecords,
    output_dir: str | Path,
    label: str = "MEAT",
    source: dict | None = None,
    k: int = DEFAULT_K,
    layer: str | None = None,
    episode: int | None = None,
) -> dict:
    """Write one model's routing report into output_dir and return its analysis (with "files").

    Files: metrics.json; table3.{md,csv,json}; layers.{md,csv,json} (Tables 6/7); usage_by_role.{csv,json};
    records.csv; fig6_gating.{png,csv,json}; fig7_timeline.{png,csv,json}; fig8_timeline_mean.{png,csv,json};
    usage_by_phase.{png,csv,json} (when two phases or more are known); fig10_pca.{png,csv,json} (when hidden
    states were sampled); report.md.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = analyze(records, k=k)
    result["label"] = label
    result["source"] = source or {}
    result["phase_names"] = records.phase_names
    files: list[Path] = [write_json(out / "metrics.json", result)]

    files.append(out / "table3.md")
    (out / "table3.md").write_text(table3_markdown({label: result}, task_name(source or {})))
    files.append(write_csv(out / "table3.csv", table3_rows({label: result})))
    files.append(write_json(out / "table3.json", table3_rows({label: result})))

    rows = layer_rows(result)
    (out / "layers.md").write_text(layers_markdown(result, f"{label}: layer-level routing statistics"))
    files += [out / "layers.md", write_csv(out / "layers.csv", rows), write_json(out / "layers.json", rows)]

    roles = role_rows(records)
    files += [write_csv(out / "usage_by_role.csv", roles), write_json(out / "usage_by_role.json", roles)]
    files.append(write_csv(out / "records.csv", record_rows(records)))

    figures: dict[str, str] = {}
    if records.n_records:
        episode = int(records.episode.min()) if episode is None else episode
        picks = sample_records(records, 6, episode)
        data = fig6_data(records, picks, label)
        files += [write_csv(out / "fig6_gating.csv", data), write_json(out / "fig6_gating.json", data)]
        files.append(plot_fig6([(label, records, picks)], out / "fig6_gating.png"))
        figures["fig6"] = "fig6_gating.png"

        data = fig7_data(records, episode)
        files += [write_csv(out / "fig7_timeline.csv", data), write_json(out / "fig7_timeline.json", data)]
        files.append(plot_fig7(records, episode, out / "fig7_timeline.png", label))
        figures["fig7"] = "fig7_timeline.png"

        data = fig8_data(records)
        files += [
            write_csv(out / "fig8_timeline_mean.csv", data),
            write_json(out / "fig8_timeline_mean.json", data),
        ]
        files.append(plot_fig8(records, out / "fig8_timeline_mean.png", label))
        figures["fig8"] = "fig8_timeline_mean.png"

        usage = phase_usage_rows(records)
        if len({row["phase"] for row in usage}) >= 2:  # experts against task phases: the phases must vary
            files.append(write_csv(out / "usage_by_phase.csv", usage))
            files.append(write_json(out / "usage_by_phase.json", usage))
            by = "task" if (source or {}).get("phase_column") == "task_index" else "task phase"
            files.append(plot_phase_usage(usage, records.n_experts, out / "usage_by_phase.png", label, by))
            figures["usage_by_phase"] = "usage_by_phase.png"

    layer = layer or default_layer(records)
    pca_rows, pca_meta = fig10_data(records, layer)
    if pca_rows:
        files += [
            write_csv(out / "fig10_pca.csv", pca_rows),
            write_json(out / "fig10_pca.json", {**pca_meta, "points": pca_rows}),
        ]
        files.append(plot_fig10(records, pca_rows, pca_meta, out / "fig10_pca.png", label))
        figures["fig10"] = "fig10_pca.png"

    (out / "report.md").write_text(report_markdown({label: result}, {label: figures}, source or {}))
    files.append(out / "report.md")
    result["files"] = [str(f) for f in files]
    result["figures"] = figures
    return result


def report_markdown(
    results: dict[str, dict], figures: dict[str, dict[str, str]], source: dict, prefix: dict | None = None
) -> str:
    """report.md: Table 3, Tables 6/7 per model and the figures."""
    prefix = prefix or {}
    text = "# MEAT routing report\n\n"
    text += f"Source: `{json.dumps(nan_free(source))}`\n\n"
    first = next(iter(results.values()))
    text += (
        f"{first['n_records']} routing records (one per policy inference), {first['n_experts']} experts, "
        f"top-{first['top_k']}, k = {first['k']} nearest neighbours.\n\n"
    )
    text += "## Table 3 layout: model mean of per-layer values\n\n"
    text += table3_markdown(results, task_name(source)) + "\n"
    for label, result in results.items():
        text += (
            "## "
            + label
            + "\n\n"
            + layers_markdown(result, f"{label}: layer-level routing statistics")
            + "\n"
        )
        for key, title in (
            ("fig6", "Fig. 6: gating samples"),
            ("fig7", "Fig. 7/9: expert timeline of one rollout"),
            ("fig8", "Fig. 8: timeline averaged over rollouts"),
            ("usage_by_phase", "Expert usage by task phase"),
            ("fig10", "Fig. 10: PCA of hidden states before routing"),
        ):
            if key in figures.get(label, {}):
                text += f"### {title}\n\n![{title}]({prefix.get(label, '')}{figures[label][key]})\n\n"
    return text


def write_comparison(
    models: dict[str, tuple[RoutingRecords, dict]], output_dir: str | Path, source: dict | None = None
) -> list[Path]:
    """Side-by-side files for several models (each already reported in output_dir/<slug>/).

    Args:
        models: label -> (records, result of `write_report`), in table order.

    Files: table3.{md,csv,json} with one row per model, fig6_gating_compare.{png,csv,json} (the same
    sampled timesteps for every model where they exist), and report.md linking the per-model reports.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {label: result for label, (_, result) in models.items()}
    files = []
    (out / "table3.md").write_text(table3_markdown(results, task_name(source or {})))
    files += [out / "table3.md", write_csv(out / "table3.csv", table3_rows(results))]
    files.append(write_json(out / "table3.json", table3_rows(results)))
    panels, data = [], []
    first_records = next(iter(models.values()))[0]
    reference = sample_records(first_records, 6)
    wanted = [(int(first_records.episode[r]), int(first_records.step[r])) for r in reference]
    for label, (records, _) in models.items():
        lookup = {
            (int(e), int(s)): i for i, (e, s) in enumerate(zip(records.episode, records.step, strict=True))
        }
        picks = np.array([lookup[w] for w in wanted if w in lookup], dtype=np.int64)
        panels.append((label, records, picks))
        data += fig6_data(records, picks, label)
    if any(len(p) for _, _, p in panels):
        files.append(plot_fig6(panels, out / "fig6_gating_compare.png"))
        files += [
            write_csv(out / "fig6_gating_compare.csv", data),
            write_json(out / "fig6_gating_compare.json", data),
        ]
    figures = {label: result.get("figures", {}) for label, result in results.items()}
    prefixes = {label: f"{slug(label)}/" for label in results}
    text = report_markdown(results, figures, source or {}, prefixes)
    if (out / "fig6_gating_compare.png").exists():
        text = text.replace(
            "## Table 3 layout",
            "## Fig. 6: gating samples side by side\n\n![Fig. 6 compare](fig6_gating_compare.png)\n\n"
            "## Table 3 layout",
            1,
        )
    (out / "report.md").write_text(text)
    files.append(out / "report.md")
    return files


def slug(label: str) -> str:
    """A directory name for a model label: "Aux-free" -> "aux-free"."""
    cleaned = "".join(c.lower() if c.isalnum() else "-" for c in label).strip("-")
    return "-".join(part for part in cleaned.split("-") if part) or "model"
