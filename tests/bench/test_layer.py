"""The MoE layer micro-benchmark on tiny dims: its cases, token counts and page-fault counts."""

import mmap

import torch

from lerobot_meat.bench.layer import encoder_tokens, time_layers_interleaved
from lerobot_meat.bench.settings import BenchmarkSettings


def test_quick_run_has_every_case_of_the_layer_benchmark(quick_run):
    layer = quick_run.layer
    # batches {1, 2} x {decoder, encoder} x {inference, forward_backward}
    assert [(case.batch, case.stack, case.mode) for case in layer.cases] == [
        (batch, stack, mode)
        for batch in (1, 2)
        for stack in ("decoder", "encoder")
        for mode in ("inference", "forward_backward")
    ]
    assert [case.tokens for case in layer.cases[::2]] == [10, 3, 20, 6]
    for case in layer.cases:
        assert case.moe_ms.n == case.dense_ms.n == 2
        assert case.ratio == case.moe_ms.median / case.dense_ms.median
        assert case.ratio_of_min == case.moe_ms.min / case.dense_ms.min
        assert 0 < case.ratio_ci95[0] <= case.ratio_ci95[1]
        assert case.moe_page_faults >= 0 and case.dense_page_faults >= 0
    dims = layer.dims
    assert (dims.dim_model, dims.dim_feedforward, dims.dense_feedforward) == (32, 64, 64 * 3)
    assert layer.profile.moe_inference.total_ms > 0 and layer.profile.dense_forward_backward.total_ms > 0


def test_encoder_tokens_are_latent_state_and_one_per_feature_pixel_and_camera():
    assert encoder_tokens(BenchmarkSettings()) == 2 + 15 * 20  # 480x640 -> 15x20 feature map
    # Every stride-2 stage rounds up, so 481 rows give 16, and two cameras give twice the pixels.
    assert encoder_tokens(BenchmarkSettings(image_size=(481, 640), cameras=("top", "wrist"))) == 2 + 2 * 320


class _TouchesFreshMemory(torch.nn.Module):
    """Maps 16 MiB of fresh anonymous memory per call and writes one byte per page: one fault per page.

    (A large tensor would not do: after earlier tests glibc may serve it from already-resident heap.)
    """

    SIZE = 16 * 2**20

    def forward(self, x):
        with mmap.mmap(-1, self.SIZE) as fresh:
            fresh.madvise(mmap.MADV_NOHUGEPAGE)  # one fault per base page even where THP is "always"
            for offset in range(0, self.SIZE, mmap.PAGESIZE):
                fresh[offset] = 1
        return x


def test_layer_timing_counts_the_page_faults_of_each_layer():
    x = torch.zeros(2, 1, 4)  # (S, B, D)
    layers = {"fresh_memory": _TouchesFreshMemory(), "identity": torch.nn.Identity()}
    times, faults = time_layers_interleaved(
        layers, x, torch.zeros_like(x), "inference", repetitions=3, device=torch.device("cpu")
    )
    assert all(len(times[name]) == len(faults[name]) == 3 for name in layers)
    assert min(faults["fresh_memory"]) >= _TouchesFreshMemory.SIZE // mmap.PAGESIZE
    assert min(faults["fresh_memory"]) > 10 * max(faults["identity"]), faults
