#!/usr/bin/env bash
# The full MEAT benchmark on one CUDA GPU (sized for an H100: a few minutes, well under its 80 GB).
#
#   benchmarks/gpu/bench_gpu.sh [OUT_DIR] [extra lerobot-meat-bench flags...]
#
# OUT_DIR defaults to $OUT if set, else ./bench_gpu. Four calls, each writing its own files, so that a run cut
# off by a time limit still leaves the earlier ones:
#   1. the MoE layer micro-benchmark (seconds on a GPU) -> OUT_DIR/cuda_layer/benchmark.{json,md};
#   2. all four policies -> OUT_DIR/cuda_policies/benchmark.{json,md};
#   3. eager against torch.compile (benchmarks/compiled_vs_eager.py) for MEAT, ACT and the dense ACT in fp32
#      -> OUT_DIR/cuda_compiled_fp32/compiled_vs_eager.json;
#   4. the same for MEAT and the dense ACT under bf16 autocast with CUDA graphs (--compile_mode=reduce-overhead)
#      -> OUT_DIR/cuda_cudagraphs_bf16/compiled_vs_eager.json.
# 1 and 2 include torch.profiler op tables. The GPU's name and driver go to OUT_DIR/gpu.txt and the console log
# to OUT_DIR/log.txt. Extra flags are appended to calls 1 and 2, so they override the ones below (e.g.
# `--batch_size=8`; not --policies / --layer); COMPILED_FLAGS (e.g. `--quick=true`) go to calls 3 and 4.
# Needs the project installed (`pip install -e .`; on a machine that has only torch,
# benchmarks/gpu/run_on_device.sh installs carried wheels and calls this script); nothing is downloaded
# (random weights, no ImageNet backbone, HF_HUB_OFFLINE=1). DEVICE=cpu runs the same commands on the CPU
# (with --quick=true and COMPILED_FLAGS=--quick=true: a smoke test of this script).
#
# Batch 32 is the paper's training batch for the transformer models (Table 9). fp32, as LeRobot trains ACT by
# default (use_amp=False), with the TF32 matmuls and cudnn.benchmark that lerobot-train and lerobot-eval turn
# on for CUDA (recorded in the JSON; add --lerobot_cuda_flags=false for PyTorch's defaults, full-fp32 matmuls).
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

bench() {  # bench NAME FLAGS...: one lerobot-meat-bench call, writing OUT_DIR/<device>_NAME/benchmark.{json,md}
    local name="$1"
    shift
    "$PYTHON" -m lerobot_meat.bench \
        --device="$DEVICE" \
        --batch_size=32 \
        --profile=true \
        --progress=false \
        --output_dir="$OUT_DIR/${DEVICE}_$name" \
        "$@" 2>&1 | tee -a "$OUT_DIR/log.txt"
}

: >"$OUT_DIR/log.txt"
status=0  # a failed layer call does not stop the policy call; the script's exit status reports either
bench layer --policies=false --layer_batches='[1,8,32]' --layer_repetitions=50 "$@" || status=$?
bench policies --layer=false --repetitions=20 --warmup=3 --act_select_steps=20 "$@" || status=$?

compiled() {  # compiled NAME FLAGS...: one compiled_vs_eager.py call, writing OUT_DIR/<device>_NAME/
    local name="$1"
    shift
    "$PYTHON" "$(dirname "$0")/../compiled_vs_eager.py" \
        --device="$DEVICE" \
        --repetitions=10 \
        --batch_size=32 \
        --image_height=480 \
        --image_width=640 \
        --output_dir="$OUT_DIR/${DEVICE}_$name" \
        "$@" ${COMPILED_FLAGS:-} 2>&1 | tee -a "$OUT_DIR/log.txt"
}
compiled compiled_fp32 || status=$?
compiled cudagraphs_bf16 --models='[meat,dense_act]' --compile_mode=reduce-overhead --mixed_precision=bf16 || status=$?
exit "$status"
