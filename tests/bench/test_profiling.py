"""torch.profiler summaries: each CUDA kernel counted once, per call."""

from types import SimpleNamespace

import pytest
import torch
from torch.autograd import DeviceType

from lerobot_meat.bench.profiling import profile_ops, summarize_profile
from lerobot_meat.bench.records import OpTime


def _event(key, device_type, device_us=0.0, cpu_us=0.0, count=2, annotation=False):
    return SimpleNamespace(
        key=key,
        device_type=device_type,
        self_device_time_total=device_us,
        self_cpu_time_total=cpu_us,
        count=count,
        is_user_annotation=annotation,
    )


def test_cuda_profile_counts_each_kernel_once():
    """Kineto's averages hold a kernel as its own CUDA event and again in its launching op's device time."""
    events = [
        _event("aten::mm", DeviceType.CPU, device_us=600.0, cpu_us=40.0),
        _event("aten::add", DeviceType.CPU, device_us=200.0, cpu_us=20.0),
        _event("Optimizer.step#AdamW.step", DeviceType.CPU, device_us=200.0, cpu_us=10.0, annotation=True),
        _event("sm90_xmma_gemm_f32", DeviceType.CUDA, device_us=600.0),
        _event("vectorized_elementwise_kernel", DeviceType.CUDA, device_us=200.0),
        _event("Optimizer.step#AdamW.step", DeviceType.CUDA, device_us=200.0, annotation=True),
    ]
    cuda = summarize_profile(events, on_cuda=True, n_calls=2)
    assert cuda.total_ms == pytest.approx(0.4)  # (600 + 200) us over 2 calls, not 1.0 or 0.9
    assert [op.op for op in cuda.ops] == ["aten::mm", "aten::add"]
    assert cuda.ops[0] == OpTime(op="aten::mm", self_ms=pytest.approx(0.3), calls=1.0)
    cpu = summarize_profile(events[:3], on_cuda=False, n_calls=2, top=1)
    assert cpu.total_ms == pytest.approx(0.035)
    assert cpu.ops == [OpTime(op="aten::mm", self_ms=pytest.approx(0.02), calls=1.0)]


def test_cpu_profile_of_real_calls_lists_their_ops():
    a, b = torch.randn(64, 64), torch.randn(64, 64)
    table = profile_ops(lambda: a @ b, torch.device("cpu"), n_calls=3)
    assert table.total_ms > 0
    mm = next(op for op in table.ops if op.op == "aten::mm")
    assert mm.calls == 1.0  # per call, over the 3 calls
