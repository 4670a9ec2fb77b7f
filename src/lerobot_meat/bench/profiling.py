"""torch.profiler op tables: where the time of a call goes, per op, per call."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch
from torch.autograd import DeviceType
from torch.profiler import ProfilerActivity, profile

from lerobot_meat.bench.measure import synchronize
from lerobot_meat.bench.records import OpTime, ProfileTable


def profile_ops(fn: Callable[[], Any], device: torch.device, n_calls: int = 1, top: int = 12) -> ProfileTable:
    """torch.profiler over `n_calls` calls of `fn`: the ops with the most self time, per call.

    On CPU the times are host self times; on CUDA kernel times, each kernel counted once
    (`summarize_profile`).
    """
    activities = [ProfilerActivity.CPU]
    if device.type == "cuda":
        activities.append(ProfilerActivity.CUDA)
    with profile(activities=activities) as prof:
        for _ in range(n_calls):
            fn()
        synchronize(device)
    return summarize_profile(prof.key_averages(), on_cuda=device.type == "cuda", n_calls=n_calls, top=top)


def summarize_profile(events: Iterable[Any], on_cuda: bool, n_calls: int = 1, top: int = 12) -> ProfileTable:
    """`profile_ops`'s summary of torch.profiler's `key_averages()`: total and top ops, per call.

    On CUDA, Kineto lists each kernel twice: as its own CUDA event and inside the self device time of the op
    that launched it (user annotations such as the optimizer step add it once more). The total counts the
    kernels once; the table lists ops (CPU events), each with the kernel time it launched.
    """
    events = list(events)
    if on_cuda:
        total_us = sum(
            e.self_device_time_total
            for e in events
            if e.device_type == DeviceType.CUDA and not e.is_user_annotation
        )
        ops = [e for e in events if e.device_type == DeviceType.CPU and not e.is_user_annotation]

        def self_us(event: Any) -> float:
            return event.self_device_time_total
    else:
        total_us = sum(e.self_cpu_time_total for e in events)
        ops = events

        def self_us(event: Any) -> float:
            return event.self_cpu_time_total

    ops = sorted(ops, key=self_us, reverse=True)
    return ProfileTable(
        total_ms=total_us / n_calls / 1e3,
        ops=[
            OpTime(op=e.key, self_ms=self_us(e) / n_calls / 1e3, calls=e.count / n_calls)
            for e in ops[:top]
            if self_us(e) > 0
        ],
    )
