#!/usr/bin/env bash
# The full MEAT benchmark on one CUDA GPU (sized for an H100: a few minutes, well under its 80 GB).
#
#   examples/bench_gpu.sh [OUT_DIR] [extra lerobot-meat-bench flags...]
#
# OUT_DIR defaults to $OUT if set, else ./bench_gpu. Writes OUT_DIR/benchmark_cuda.{json,md} (all four
# policies, the MoE layer micro-benchmark and torch.profiler op tables), the GPU's name and driver in
# OUT_DIR/gpu.txt and the console log in OUT_DIR/log.txt. Extra flags are appended, so they override the ones
# below (e.g. `--batch-size 8`). Needs the project installed (`pip install -e .`; on a machine that has only
# torch, examples/gpu/run_on_device.sh installs carried wheels and calls this script); nothing is downloaded
# (random weights, no ImageNet backbone, HF_HUB_OFFLINE=1). DEVICE=cpu runs the same command on the CPU.
#
# Batch 32 is the paper's training batch for the transformer models (Table 9). fp32, as LeRobot trains ACT by
# default (use_amp=False), with PyTorch's default TF32 settings (recorded in the JSON).
set -euo pipefail

OUT_DIR="${1:-${OUT:-bench_gpu}}"
shift || true
PYTHON="${PYTHON:-python}"
DEVICE="${DEVICE:-cuda}"
mkdir -p "$OUT_DIR"
export HF_HUB_OFFLINE=1 PYTHONUNBUFFERED=1

if command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$OUT_DIR/gpu.txt" 2>&1 || true
fi

"$PYTHON" -m lerobot_meat.benchmark \
    --device "$DEVICE" \
    --batch-size 32 \
    --repetitions 20 \
    --warmup 3 \
    --act-select-steps 20 \
    --layer-batches 1 8 32 \
    --layer-repetitions 50 \
    --profile \
    --no-progress \
    --output "$OUT_DIR/benchmark_$DEVICE.json" \
    --markdown "$OUT_DIR/benchmark_$DEVICE.md" \
    "$@" 2>&1 | tee "$OUT_DIR/log.txt"
