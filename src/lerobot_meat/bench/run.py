"""A whole benchmark run: the environment record, the CUDA backend flags, the parts that were asked for."""

from __future__ import annotations

import contextlib
import os
import platform
import time
from collections.abc import Iterator
from dataclasses import replace

import psutil
import torch

from lerobot_meat.bench.layer import benchmark_moe_layer
from lerobot_meat.bench.measure import peak_rss_mb
from lerobot_meat.bench.models import check_models_importable
from lerobot_meat.bench.policies import benchmark_policies
from lerobot_meat.bench.records import BenchmarkRun, CudaEnvironment, Environment
from lerobot_meat.bench.settings import BenchmarkSettings
from lerobot_meat.machine import cpu_name


def environment(settings: BenchmarkSettings) -> Environment:
    """What the numbers are being measured on, with the load average at the start."""
    import lerobot

    device = torch.device(settings.device)
    cuda_details = None
    if device.type == "cuda":
        cuda_details = CudaEnvironment(
            gpu=torch.cuda.get_device_name(device),
            cuda=torch.version.cuda,
            tf32_matmul=torch.backends.cuda.matmul.allow_tf32,
            cudnn_tf32=torch.backends.cudnn.allow_tf32,
            cudnn_benchmark=torch.backends.cudnn.benchmark,
        )
    return Environment(
        python=platform.python_version(),
        torch=torch.__version__,
        lerobot=getattr(lerobot, "__version__", "unknown"),
        platform=platform.platform(),
        cpu=cpu_name(),
        cpu_count=os.cpu_count(),
        torch_threads=torch.get_num_threads(),
        total_memory_gb=psutil.virtual_memory().total / 2**30,
        device=settings.device,
        load_average_start=list(os.getloadavg()),
        cuda_details=cuda_details,
    )


@contextlib.contextmanager
def lerobot_cuda_backends(device: torch.device, enabled: bool) -> Iterator[None]:
    """On CUDA, the backend flags lerobot-train and lerobot-eval set before they run a policy (cuDNN
    autotuning, TF32 matmuls), restored on exit. On the CPU, or when not `enabled`, nothing changes.
    """
    if device.type != "cuda" or not enabled:
        yield
        return
    previous = (torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32)
    torch.backends.cudnn.benchmark = True
    torch.backends.cuda.matmul.allow_tf32 = True
    try:
        yield
    finally:
        torch.backends.cudnn.benchmark, torch.backends.cuda.matmul.allow_tf32 = previous


def run_benchmark(settings: BenchmarkSettings) -> BenchmarkRun:
    """The parts of the benchmark `settings` asks for, as one `BenchmarkRun`.

    Raises `models.DiffusionUnavailableError` before anything is built when the diffusion model is asked
    for and LeRobot's Diffusion Policy does not import.
    """
    check_models_importable(settings)
    previous_threads = torch.get_num_threads()
    if settings.threads is not None:
        torch.set_num_threads(settings.threads)
    try:
        # The environment is recorded inside the flags, so it reports the ones the figures were measured with.
        with lerobot_cuda_backends(torch.device(settings.device), settings.lerobot_cuda_flags):
            env = environment(settings)
            start = time.perf_counter()
            policies = benchmark_policies(settings) if settings.run_policies else None
            layer = benchmark_moe_layer(settings) if settings.run_layer else None
            wall_time_s = time.perf_counter() - start
            env = replace(env, load_average_end=list(os.getloadavg()), process_peak_rss_mb=peak_rss_mb())
    finally:
        torch.set_num_threads(previous_threads)  # a library call should not leave the process changed
    return BenchmarkRun(
        settings=settings, environment=env, policies=policies, layer=layer, wall_time_s=wall_time_s
    )
