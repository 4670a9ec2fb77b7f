"""Settings refuse what would fail or silently mismeasure later."""

import pytest
import torch

from lerobot_meat.bench.settings import QUICK_TRANSFORMER_DIMS, BenchmarkSettings, quick_settings


@pytest.mark.parametrize("device", ["tpu", "cuda:x", "meta"])
def test_unknown_device_is_refused_with_the_allowed_values(device):
    with pytest.raises(ValueError, match=r"device must be cpu, cuda or cuda:N"):
        BenchmarkSettings(device=device)


def test_cuda_index_beyond_the_visible_devices_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match=r"--device=cuda:3: there are only 1 CUDA device"):
        BenchmarkSettings(device="cuda:3")
    assert BenchmarkSettings(device="cuda:0").device == "cuda:0"


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"models": ("meat", "gpt")}, "models must be a non-empty subset"),
        ({"models": ()}, "models must be a non-empty subset"),
        ({"optimizer": "sgd"}, "optimizer must be fused, foreach or for-loop"),
        ({"repetitions": 0}, "must be >= 1"),
        ({"warmup": -1}, "warmup >= 0"),
    ],
)
def test_invalid_settings_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        BenchmarkSettings(**overrides)


def test_quick_settings_are_tiny_and_marked_and_take_overrides():
    settings = quick_settings(repetitions=3)
    assert settings.quick and settings.repetitions == 3
    assert settings.transformer_dims == QUICK_TRANSFORMER_DIMS
    assert settings.transformer_dims is not QUICK_TRANSFORMER_DIMS  # a run cannot change the shared dims
    assert not BenchmarkSettings().quick
