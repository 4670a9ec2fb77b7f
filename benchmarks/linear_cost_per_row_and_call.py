"""The cost of a minor page fault, and of an `nn.Linear` call per input row and per call, on one CPU thread.

Behind docs/benchmark_runs/cpu_2026-12-13_benchmark.md ("A per-call cost per weight element", "Page
faults"). Run with the project's
venv on an idle machine: `.venv/bin/python benchmarks/linear_cost_per_row_and_call.py`.
Prints (1) the cost of a minor page fault, (2) the time of an M x 512 input through a 512 -> 3200 (an
expert's) and a 512 -> 9600 (the dense layer's) `nn.Linear` with the weights coming from DRAM, and through
oneDNN's pre-packed `torch.utils.mkldnn.to_mkldnn(Linear)`, each with a fit time = a * M + b (b: the per-call
cost of one weight matrix). Output of the 2026-12-13 run: linear_cost_per_row_and_call_2026-12-13.txt.
"""

import mmap
import resource
import statistics
import time

import numpy as np
import torch
from torch.utils import mkldnn as mkldnn_utils

torch.set_num_threads(1)
torch.manual_seed(0)

per_fault_us = []
for _ in range(10):
    with mmap.mmap(-1, 64 * 2**20) as fresh:
        pages = np.frombuffer(fresh, dtype=np.uint8)
        faults_before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        start = time.perf_counter()
        pages[::4096] = 1
        seconds = time.perf_counter() - start
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_before
        del pages
    per_fault_us.append(seconds / faults * 1e6)
print(f"page fault: median {statistics.median(per_fault_us):.2f} us ({faults} faults per try, 10 tries)")

ROWS = (25, 50, 100, 200, 400)
evict = torch.empty(48 * 2**20 // 4)
inputs = {m: torch.randn(m, 512) for m in ROWS}


def fit(label: str, layers: list[torch.nn.Module]) -> None:
    """Median time per call at each M, weights from DRAM, and the least-squares line a * M + b."""
    times = {m: [] for m in ROWS}
    with torch.no_grad():
        for rep in range(30):
            for m in ROWS:
                evict.fill_(rep)  # the weights come from DRAM, as in the MoE layer
                start = time.perf_counter()
                layers[rep % len(layers)](inputs[m])
                times[m].append(time.perf_counter() - start)
    ms = [statistics.median(times[m]) * 1e3 for m in ROWS]
    design = np.array([[m, 1.0] for m in ROWS])
    (per_row, per_call), *_ = np.linalg.lstsq(design, np.array(ms), rcond=None)
    cells = " ".join(f"M={m}: {t:.2f} ms" for m, t in zip(ROWS, ms, strict=True))
    print(f"{label}: {cells}; fit {per_row * 1e3:.1f} us per row + {per_call:.3f} ms per call")


# An expert's linear1 (512 -> 3200) and the dense layer's (512 -> 9600), several in rotation so that the
# weights in play exceed the 32 MiB L3; then oneDNN's pre-packed version of the expert's.
expert = [torch.nn.Linear(512, 3200) for _ in range(6)]
fit("nn.Linear 512x3200", expert)
fit("nn.Linear 512x9600", [torch.nn.Linear(512, 9600) for _ in range(3)])
fit("to_mkldnn(Linear) 512x3200", [mkldnn_utils.to_mkldnn(layer) for layer in expert])
