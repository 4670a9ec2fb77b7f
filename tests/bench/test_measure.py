"""Measurement primitives: page-fault counts, peak memory growth, the interleaving order."""

import mmap

import torch

from lerobot_meat.bench.measure import PeakMemory, mb, rotated, tensor_bytes, time_and_count_faults

CPU = torch.device("cpu")


def _touch_fresh_pages(size: int) -> None:
    with mmap.mmap(-1, size) as fresh:
        fresh.madvise(mmap.MADV_NOHUGEPAGE)  # one fault per base page even where THP is "always"
        for offset in range(0, size, mmap.PAGESIZE):
            fresh[offset] = 1


def test_fault_count_covers_the_pages_a_call_touches_anew():
    pages = 1024
    seconds, faults = time_and_count_faults(lambda: _touch_fresh_pages(pages * mmap.PAGESIZE), CPU)
    assert seconds > 0
    assert faults >= pages


def test_cpu_peak_memory_sees_a_transient_allocation_freed_before_the_end():
    size = 64 * 2**20

    def allocate_and_free() -> None:
        block = torch.ones(size // 4)  # written, so resident
        block.add_(1.0)
        del block

    with PeakMemory(CPU, interval_s=0.0005) as memory:
        for _ in range(20):  # several chances for the sampling thread to see it
            allocate_and_free()
    assert memory.source == "cpu_rss"
    assert memory.peak_bytes >= size // 2


def test_interleaving_starts_each_repetition_with_the_next_item():
    assert [rotated(["a", "b", "c"], rep) for rep in range(4)] == [
        ["a", "b", "c"],
        ["b", "c", "a"],
        ["c", "a", "b"],
        ["a", "b", "c"],
    ]


def test_sizes_count_every_element_at_its_width():
    assert tensor_bytes(iter([torch.zeros(10), torch.zeros(4, dtype=torch.float16)])) == 48
    assert mb(3 * 2**20) == 3.0
