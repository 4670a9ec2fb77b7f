"""The JSON layout of a run: the keys of the raw runs in docs/benchmark_runs/, optional parts left out."""

import dataclasses
import json
from pathlib import Path

import pytest

from lerobot_meat.bench.records import LayerCase, MemoryFigures, ModelResult, TimingSummary

RAW_RUNS = sorted((Path(__file__).parents[2] / "docs" / "benchmark_runs").glob("*.json"))
# Whose keys vary by what was run rather than by the code: models, pairs, profile tables, model configs.
_FREE_KEYS = ("models", "ratios", "ratio_ci95", "profile", "select_action_steps", "diffusion_overrides")


def key_paths(value, prefix=""):
    """Every key path of a JSON value; under _FREE_KEYS the keys become "*", list items share "[]"."""
    paths = set()
    if isinstance(value, dict):
        for key, item in value.items():
            name = "*" if prefix.rsplit("/", 1)[-1] in _FREE_KEYS else key
            if name == "config" or prefix.endswith("/diffusion_overrides"):
                paths.add(f"{prefix}/{name}")
                continue
            paths.add(f"{prefix}/{name}")
            paths |= key_paths(item, f"{prefix}/{name}")
    elif isinstance(value, list) and value and isinstance(value[0], dict):
        paths |= key_paths(value[0], f"{prefix}[]")
    return paths


@pytest.fixture(scope="module")
def quick_json(quick_run):
    from lerobot_meat.bench.report import PerformanceTargets, evaluate_targets

    verdicts = evaluate_targets(quick_run, PerformanceTargets(1.1, 1.1, 16.0))
    return json.loads(json.dumps(quick_run.to_dict(verdicts)))


def test_the_raw_runs_are_there():
    assert len(RAW_RUNS) >= 10


@pytest.mark.parametrize("raw_run", RAW_RUNS, ids=lambda path: path.name)
def test_a_run_writes_every_key_the_raw_runs_have(quick_json, raw_run):
    """Every key of every kept run (some older ones have fewer) is still written: they stay comparable."""
    missing = key_paths(json.loads(raw_run.read_text())) - key_paths(quick_json)
    assert not missing


def test_json_entries_are_the_record_fields(quick_json):
    names = {record: [f.name for f in dataclasses.fields(record)] for record in (ModelResult, TimingSummary)}
    for model in quick_json["models"].values():
        assert list(model) == names[ModelResult]
        assert list(model["chunk_latency_ms"]) == names[TimingSummary]
        assert list(model["memory"]) == [f.name for f in dataclasses.fields(MemoryFigures)]
    assert list(quick_json["layer"]["cases"][0]) == [f.name for f in dataclasses.fields(LayerCase)]
    assert quick_json["tokens"] == {"encoder": 3, "decoder": 10}
    assert quick_json["targets"][0]["threshold"] == "<= 1.1"


def test_parts_not_measured_are_left_out(quick_run, quick_json):
    assert "profile" in quick_json and "profile" in quick_json["layer"]
    assert "profile" not in dataclasses.replace(quick_run.policies, profile=None).to_dict()
    assert "profile" not in dataclasses.replace(quick_run.layer, profile=None).to_dict()
    assert "gpu" not in quick_json["environment"] and "cuda_details" not in quick_json["environment"]
    assert "targets" not in quick_run.to_dict()  # only when verdicts are given
    layer_only = dataclasses.replace(quick_run, policies=None).to_dict()
    assert "models" not in layer_only and "ratios" not in layer_only and "layer" in layer_only
