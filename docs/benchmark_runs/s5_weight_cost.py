"""Fifth-session measurement behind docs/benchmarks.md ("A per-call cost per weight element", "Page faults").

Run with the project's venv on an idle machine: `.venv/bin/python docs/benchmark_runs/s5_weight_cost.py`.
Prints (1) the cost of a minor page fault, (2) the time of M x 512 @ 512 x 3200 with the weights coming from
DRAM, for `nn.Linear` and for oneDNN's pre-packed `torch.utils.mkldnn.to_mkldnn(Linear)`, with a fit
time = a * M + b (b: the per-call cost of one weight matrix).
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

K, N, ROWS = 512, 3200, (25, 50, 100, 200, 400)
plain = [torch.nn.Linear(K, N) for _ in range(6)]  # 6 x 6.25 MiB in rotation: more than the 32 MiB L3
packed = [mkldnn_utils.to_mkldnn(layer) for layer in plain]
evict = torch.empty(48 * 2**20 // 4)
inputs = {m: torch.randn(m, K) for m in ROWS}
with torch.no_grad():
    for label, layers in (("nn.Linear", plain), ("to_mkldnn(Linear)", packed)):
        times = {m: [] for m in ROWS}
        for rep in range(30):
            for m in ROWS:
                evict.fill_(rep)  # the weights come from DRAM, as in the MoE layer
                start = time.perf_counter()
                layers[rep % 6](inputs[m])
                times[m].append(time.perf_counter() - start)
        ms = [statistics.median(times[m]) * 1e3 for m in ROWS]
        design = np.array([[m, 1.0] for m in ROWS])
        (per_row, per_call), *_ = np.linalg.lstsq(design, np.array(ms), rcond=None)
        cells = " ".join(f"M={m}: {t:.2f} ms" for m, t in zip(ROWS, ms, strict=True))
        print(f"{label}: {cells}; fit {per_row * 1e3:.1f} us per row + {per_call:.3f} ms per call")
