"""Fixtures of the bench tests: one --quick run shared by the tests that only read it, one thread each."""

import pytest
import torch

from lerobot_meat.bench import BenchmarkRun, quick_settings, run_benchmark


@pytest.fixture(scope="session")
def quick_run() -> BenchmarkRun:
    """Every model and the layer micro-benchmark on tiny dims (2 repetitions, layer batches 1 and 2), with
    the profiles."""
    return run_benchmark(quick_settings(profile=True))


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny ops gain nothing from a second thread, and waiting for a busy core makes them far slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
