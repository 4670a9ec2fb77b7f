"""Measurement primitives: wall-clock time, host page faults, peak memory, sizes, the interleaving order."""

from __future__ import annotations

import contextlib
import ctypes
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import psutil
import torch
from torch import Tensor


def synchronize(device: torch.device) -> None:
    # CUDA kernels are asynchronous: without this a timer measures the launch, not the work.
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn: Callable[[], Any], device: torch.device) -> float:
    """Wall-clock seconds of `fn()`, with the device synchronized before and after."""
    synchronize(device)
    start = time.perf_counter()
    fn()
    synchronize(device)
    return time.perf_counter() - start


def time_and_count_faults(fn: Callable[[], Any], device: torch.device) -> tuple[float, int]:
    """`time_call(fn, device)` and the process's minor (host) page faults during it (getrusage).

    A minor fault is the first touch of a page newly obtained from the OS: a fresh mmap, or heap regrown after
    glibc trimmed it. How many a call pays depends on the process's allocation history as well as on the
    model, and their kernel time lands inside whichever op touches the page. Host memory only: on CUDA the
    count says nothing about device memory.
    """
    faults_before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    seconds = time_call(fn, device)
    return seconds, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_before


_Item = TypeVar("_Item")


def rotated(items: list[_Item], shift: int) -> list[_Item]:
    """`items` rotated left by `shift`. Interleaved repetitions each start with another item, so that no
    item always runs right after the same other one."""
    shift %= len(items)
    return items[shift:] + items[:shift]


def release_free_heap() -> None:
    """Give freed heap memory back to the OS (glibc), so the next RSS growth reflects new allocations."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


class PeakMemory:
    """Peak memory growth above the level at entry, for the code inside the `with` block.

    On CUDA this is exact: `torch.cuda.max_memory_allocated` minus the allocation at entry. On CPU it is the
    process RSS, sampled by a background thread every `interval_s` (the allocator gives no peak figure); freed
    heap is trimmed first so that reused, already-resident memory does not hide growth.
    """

    def __init__(self, device: torch.device, interval_s: float = 0.002):
        self.device = device
        self.interval_s = interval_s
        self.peak_bytes = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._base = 0
        self._max = 0
        self._process = psutil.Process()

    @property
    def source(self) -> str:
        return "cuda_max_memory_allocated" if self.device.type == "cuda" else "cpu_rss"

    def _rss(self) -> int:
        return self._process.memory_info().rss

    def _sample(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._max = max(self._max, self._rss())

    def __enter__(self) -> PeakMemory:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self._base = torch.cuda.memory_allocated(self.device)
            torch.cuda.reset_peak_memory_stats(self.device)
        else:
            release_free_heap()
            self._base = self._max = self._rss()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self.peak_bytes = torch.cuda.max_memory_allocated(self.device) - self._base
        else:
            self._stop.set()
            assert self._thread is not None
            self._thread.join()
            self._max = max(self._max, self._rss())
            self.peak_bytes = max(self._max - self._base, 0)


def tensor_bytes(tensors: Iterator[Tensor]) -> int:
    return sum(t.numel() * t.element_size() for t in tensors)


def mb(n_bytes: float) -> float:
    return n_bytes / 2**20


def peak_rss_mb() -> float:
    """The process's peak resident memory so far."""
    # ru_maxrss is in KiB on Linux, in bytes on macOS.
    scale = 1 if sys.platform == "darwin" else 1024
    return mb(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale)
