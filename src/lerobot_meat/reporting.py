"""A report's files, written the same way by every report of the lab: NaN-safe JSON, CSV, Markdown
tables and figure PNGs (drawn on `matplotlib.figure.Figure` objects, never through pyplot's global state)."""

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value)}")


def nan_free(value):
    """NaN/inf -> None (recursively through dicts and lists), so the JSON is standard."""
    if isinstance(value, dict):
        return {str(k): nan_free(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [nan_free(v) for v in value]
    if isinstance(value, float | np.floating) and not math.isfinite(float(value)):
        return None
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_json(path: Path, data) -> Path:
    """`data` as standard JSON (NaN/inf as null, NumPy values as Python ones), indented."""
    path.write_text(json.dumps(nan_free(data), indent=2, default=_json_default) + "\n")
    return path


def write_csv(path: Path, rows: Sequence[dict]) -> Path:
    """Rows of dicts with the same keys (the first row's keys are the header)."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["empty"])
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
            )
    return path


def format_value(value, spec: str) -> str:
    """A table cell: "n/a" for a missing or non-finite value; `spec` "pct" (0.123 -> 12.3%), "signed_pct"
    (0.123 -> +12.3) or a format string."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if spec == "pct":
        return f"{100 * value:.1f}%"
    if spec == "signed_pct":
        return f"{100 * value:+.1f}"
    return spec.format(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub Markdown table of already formatted cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def save_figure(fig: "Figure", path: Path, dpi: int = 120, **savefig: Any) -> Path:
    """A `matplotlib.figure.Figure` drawn on its own Agg canvas (no pyplot, no global backend, no display)
    into `path`, its folder made if needed; `savefig` goes to `Figure.savefig` (e.g. bbox_inches)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 - only reports draw

    if fig.canvas is None or not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, **savefig)
    return path
