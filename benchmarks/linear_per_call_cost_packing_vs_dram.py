"""Is the per-call part b of an `nn.Linear`'s time a * M + b weight packing, or reading weights from DRAM?

The follow-up to linear_cost_per_row_and_call.py, behind
docs/benchmark_runs/cpu_2026-12-13_benchmark.md ("What b is made of"). Run with
the project's venv on an idle machine: `.venv/bin/python benchmarks/linear_per_call_cost_packing_vs_dram.py`.
Times an M x 512 input through 512 -> 3200 (an expert's linear1) and 512 -> 9600 (the dense layer's) layers,
as linear_cost_per_row_and_call.py does, in five variants:
  - `nn.Linear`, six in rotation, a 48 MiB buffer written between calls (weights from DRAM, as there);
  - the same with the buffer only read between calls (no dirty lines to write back);
  - one `nn.Linear` with nothing in between, M cycling 25..400 (its 6.25 MiB stay in the 32 MiB L3);
  - one `nn.Linear` called 30 times in a row at the same M (the "in isolation" setting of
    docs/benchmark_runs/cpu_2026-12-13_benchmark.md);
  - MKL's own pre-packed SGEMM (`torch.ops.mkl._mkl_reorder_linear_weight` / `_mkl_linear`, which
    Inductor's CPU freezing pass uses), packed once per M (it only runs packed at that M), weights from DRAM.
The 512 -> 9600 matrix runs the written-buffer, cache-warm, same-call and pre-packed variants.
If b were MKL packing the weights on every call, the pre-packed variant would lose it; if it were reading the
weights from DRAM, the cache-warm one would. Output of two runs on 2026-12-13:
linear_per_call_cost_packing_vs_dram_2026-12-13.txt.
"""

import statistics
import time

import numpy as np
import torch

torch.set_num_threads(1)
torch.manual_seed(0)

ROWS = (25, 50, 100, 200, 400)
evict = torch.empty(48 * 2**20 // 4)
inputs = {m: torch.randn(m, 512) for m in ROWS}


class MKLPacked(torch.nn.Module):
    """A Linear whose weight MKL packed once (cblas_sgemm_pack) for each row count in ROWS.

    `torch.ops.mkl._mkl_linear` runs the packed SGEMM only when the input has exactly the row count the
    weight was packed for (otherwise it falls back to the plain call), so there is one packing per M.
    """

    def __init__(self, layer: torch.nn.Linear) -> None:
        super().__init__()
        self.weight, self.bias = layer.weight.detach(), layer.bias.detach()
        self.packed = {m: torch.ops.mkl._mkl_reorder_linear_weight(self.weight, m) for m in ROWS}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = x.shape[0]
        return torch.ops.mkl._mkl_linear(x, self.packed[rows], self.weight, self.bias, rows)


def fit(label: str, layers: list[torch.nn.Module], between: str) -> None:
    """Median ms per call at each M and the line a * M + b.

    `between`: what happens to the 48 MiB buffer between calls (write, read or none), or "repeat": no buffer,
    and the 30 calls at one M run back to back instead of cycling through the M values.
    """
    times = {m: [] for m in ROWS}
    if between == "repeat":
        order = [(rep, m) for m in ROWS for rep in range(30)]
    else:
        order = [(rep, m) for rep in range(30) for m in ROWS]
    with torch.no_grad():
        for rep, m in order:
            if between == "write":
                evict.fill_(rep)
            elif between == "read":
                evict.sum()
            start = time.perf_counter()
            layers[rep % len(layers)](inputs[m])
            times[m].append(time.perf_counter() - start)
    ms = [statistics.median(times[m]) * 1e3 for m in ROWS]
    (per_row, per_call), *_ = np.linalg.lstsq(np.array([[m, 1.0] for m in ROWS]), np.array(ms), rcond=None)
    flops = [2 * m * layers[0].weight.numel() / (t * 1e-3) / 1e9 for m, t in zip(ROWS, ms, strict=True)]
    cells = " / ".join(f"{t:.2f}" for t in ms)
    rates = " / ".join(f"{f:.0f}" for f in flops)
    fitted = f"fit {per_row * 1e3:.1f} us/row + {per_call:.3f} ms"
    print(f"{label} [{between}]: ms {cells}; GFLOP/s {rates}; {fitted}")


expert = [torch.nn.Linear(512, 3200) for _ in range(6)]
with torch.no_grad():
    for m in ROWS:
        diff = (MKLPacked(expert[0])(inputs[m]) - expert[0](inputs[m])).abs().max().item()
        print(f"MKL pre-packed for M={m}: max |diff| to nn.Linear {diff:.3g}")
print(f"M = {' / '.join(map(str, ROWS))}")
fit("nn.Linear 512x3200, 6 in rotation", expert, "write")
fit("nn.Linear 512x3200, 6 in rotation", expert, "read")
fit("nn.Linear 512x3200, one, cache-warm", expert[:1], "none")
fit("nn.Linear 512x3200, one, same call in a row", expert[:1], "repeat")
fit("MKL pre-packed 512x3200, 6 in rotation", [MKLPacked(e) for e in expert], "write")
dense = [torch.nn.Linear(512, 9600) for _ in range(3)]
fit("nn.Linear 512x9600, 3 in rotation", dense, "write")
fit("nn.Linear 512x9600, one, cache-warm", dense[:1], "none")
fit("nn.Linear 512x9600, one, same call in a row", dense[:1], "repeat")
fit("MKL pre-packed 512x9600, 3 in rotation", [MKLPacked(d) for d in dense], "write")
