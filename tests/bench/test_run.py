"""A whole run: the CUDA backend flags it runs under and records, and the process state it leaves."""

import pytest
import torch

from lerobot_meat.bench import run_benchmark
from lerobot_meat.bench.run import lerobot_cuda_backends
from lerobot_meat.bench.settings import quick_settings


def _cuda_backend_flags() -> tuple[bool, bool]:
    return torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32


@pytest.fixture
def pytorch_cuda_defaults():
    """The flags at PyTorch's defaults (both off) for the test, whatever ran before; restored after."""
    saved = _cuda_backend_flags()
    torch.backends.cudnn.benchmark = torch.backends.cuda.matmul.allow_tf32 = False
    yield
    torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32 = saved


def test_cuda_backends_turn_on_tf32_and_cudnn_autotuning_and_restore_them(pytorch_cuda_defaults):
    before = _cuda_backend_flags()
    with lerobot_cuda_backends(torch.device("cuda"), enabled=True):
        assert _cuda_backend_flags() == (True, True)
    assert _cuda_backend_flags() == before
    with pytest.raises(RuntimeError), lerobot_cuda_backends(torch.device("cuda:0"), enabled=True):
        raise RuntimeError("a failed run still restores the flags")
    assert _cuda_backend_flags() == before
    for device, enabled in (("cuda", False), ("cpu", True)):
        with lerobot_cuda_backends(torch.device(device), enabled):
            assert _cuda_backend_flags() == before


@pytest.mark.parametrize("enabled", [True, False])
def test_a_cuda_run_records_the_backend_flags_it_ran_with(monkeypatch, pytorch_cuda_defaults, enabled):
    """With no part to run, a run on a (faked) CUDA device is only its environment record."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda device=None: "Test GPU")
    settings = quick_settings(device="cuda", run_policies=False, run_layer=False, lerobot_cuda_flags=enabled)
    run = run_benchmark(settings)
    cuda = run.environment.cuda_details
    assert cuda is not None and cuda.gpu == "Test GPU"
    assert (cuda.cudnn_benchmark, cuda.tf32_matmul) == (enabled, enabled)
    assert _cuda_backend_flags() == (False, False)  # restored after the run
    environment = run.to_dict()["environment"]
    assert environment["gpu"] == "Test GPU" and environment["tf32_matmul"] is enabled
    assert "cuda_details" not in environment


def test_a_run_leaves_the_thread_count_as_it_found_it():
    before = torch.get_num_threads()
    run = run_benchmark(quick_settings(threads=before + 1, run_policies=False, run_layer=False))
    assert run.environment.torch_threads == before + 1  # recorded as the run had it
    assert torch.get_num_threads() == before
    assert run.policies is None and run.layer is None
    assert run.environment.load_average_end is not None and run.environment.process_peak_rss_mb > 0
