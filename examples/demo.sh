#!/usr/bin/env bash
# The README's main-job command (`make demo`): scripted Transfer Cube demos -> lerobot-train MEAT ->
# lerobot-eval on aloha_fast -> Table 1 stage rates. CPU only, offline.
#
# Observation setup: robot state + object pose (no camera), so training needs no ResNet and evaluation no
# rendering; this is what makes learning visible within a CPU budget (see docs/scripted_data.md).
set -euo pipefail
BIN=${BIN:-.venv/bin}
# The flag that keeps lerobot-train off experiment trackers: `--wandb.*` or `--trackio.*`, per LeRobot line.
read -ra TRACKING_OFF <<<"$("$BIN/python" -c 'from lerobot_meat.compat import tracking_off_flags; print(*tracking_off_flags())')"
OUT=${OUT:-outputs/demo}
STEPS=${STEPS:-2000}
EPISODES=${EPISODES:-50}
EVAL_EPISODES=${EVAL_EPISODES:-20}
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl}

echo "== 1/4 recording $EPISODES scripted Transfer Cube episodes"
"$BIN/lerobot-meat-scripted" --task=transfer_cube --dataset.num_episodes="$EPISODES" \
    --dataset.root="$OUT/data" --cameras='[]' --environment_state=true --overwrite=true

echo "== 2/4 training MEAT for $STEPS steps with lerobot-train"
rm -rf "$OUT/train"
"$BIN/lerobot-train" --policy.type=meat --dataset.repo_id=local/demo --dataset.root="$OUT/data" \
    --policy.dim_model=128 --policy.n_heads=4 --policy.dim_feedforward=512 --policy.n_encoder_layers=2 \
    --policy.n_decoder_layers=2 --policy.n_vae_encoder_layers=2 --policy.chunk_size=50 \
    --policy.n_action_steps=50 --policy.optimizer_lr=1e-4 --policy.pretrained_backbone_weights=null \
    --policy.device=cpu --policy.push_to_hub=false --steps="$STEPS" --save_freq="$STEPS" --log_freq=100 \
    --batch_size=16 --num_workers=0 "${TRACKING_OFF[@]}" --output_dir="$OUT/train"

echo "== 3/4 evaluating on aloha_fast ($EVAL_EPISODES episodes) with lerobot-eval"
CHECKPOINT="$OUT/train/checkpoints/last/pretrained_model"
rm -rf "$OUT/eval"
"$BIN/lerobot-eval" --policy.path="$CHECKPOINT" --env.type=aloha_fast --env.task=AlohaTransferCube-v0 \
    '--env.cameras=[]' --env.environment_state=true --env.shadows=false --env.visualization_height=240 \
    --env.visualization_width=320 --eval.n_episodes="$EVAL_EPISODES" --eval.batch_size=10 \
    --policy.device=cpu --output_dir="$OUT/eval"

echo "== 4/4 stage-wise success (paper Table 1 layout)"
"$BIN/lerobot-meat-stages" --eval_info="[$OUT/eval/eval_info.json]" --task=transfer_cube --label=MEAT \
    --output_dir="$OUT"
echo
echo "dataset:    $OUT/data (scripted_summary.json: scripted success rate)"
echo "checkpoint: $CHECKPOINT"
echo "eval:       $OUT/eval/eval_info.json, videos in $OUT/eval/videos/"
echo "stages:     $OUT/stages.md"
