#!/usr/bin/env bash
# The Lite 6 flow of docs/real_robot.md on the simulated arm, offline and on CPU: lerobot-teleoperate ->
# lerobot-record with the leader -> lerobot-train MEAT -> deployment (lerobot-record --policy.path, or
# lerobot-rollout on LeRobot 0.5+).
# The simulated leader plays a scripted motion and opens / closes the gripper every 2 s.
set -euo pipefail
BIN=${BIN:-.venv/bin}
# The flag that keeps lerobot-train off experiment trackers: `--wandb.*` or `--trackio.*`, per LeRobot line.
read -ra TRACKING_OFF <<<"$("$BIN/python" -c 'from lerobot_meat.compat import tracking_off_flags; print(*tracking_off_flags())')"
OUT=${OUT:-outputs/lite6_sim}
EPISODES=${EPISODES:-4}
SECONDS_PER_EPISODE=${SECONDS_PER_EPISODE:-5}
STEPS=${STEPS:-200}
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HOME=${HF_HOME:-$OUT/hf_home}
CAMERAS='{side: {type: lite6_sim, width: 128, height: 96, fps: 20}, front: {type: lite6_sim, width: 128, height: 96, fps: 20}}'
ROBOT=(--robot.type=lite6_follower --robot.backend=mujoco "--robot.cameras=$CAMERAS")
LEADER=(--teleop.type=lite6_leader --teleop.backend=mujoco --teleop.end_effector_input=trajectory)
RECORD=(--dataset.fps=20 --dataset.episode_time_s="$SECONDS_PER_EPISODE" --dataset.reset_time_s=1
    --dataset.push_to_hub=false --play_sounds=false "--dataset.single_task=Move the arm")

# LeRobot 0.5+ runs a policy on a robot with lerobot-rollout, whose episodic strategy records as lerobot-record.
# Each wants the deployment dataset's name to start with what it is.
if [[ -x $BIN/lerobot-rollout ]]; then DEPLOY=("$BIN/lerobot-rollout" --strategy.type=episodic --fps=20) PREFIX=rollout
else DEPLOY=("$BIN/lerobot-record") PREFIX=eval; fi

echo "== 1/4 teleoperating the simulated follower from the simulated leader for 5 s"
"$BIN/lerobot-teleoperate" "${ROBOT[@]}" "${LEADER[@]}" --fps=100 --teleop_time_s=5

echo "== 2/4 recording $EPISODES episodes with the leader"
rm -rf "$OUT/data"
"$BIN/lerobot-record" "${ROBOT[@]}" "${LEADER[@]}" "${RECORD[@]}" --dataset.repo_id=local/lite6_sim \
    --dataset.root="$OUT/data" --dataset.num_episodes="$EPISODES"

echo "== 3/4 training MEAT for $STEPS steps"
rm -rf "$OUT/train"
"$BIN/lerobot-train" --policy.type=meat --dataset.repo_id=local/lite6_sim --dataset.root="$OUT/data" \
    --dataset.video_backend=pyav --policy.dim_model=128 --policy.n_heads=4 --policy.dim_feedforward=256 \
    --policy.n_encoder_layers=2 --policy.n_decoder_layers=2 --policy.n_vae_encoder_layers=2 \
    --policy.chunk_size=20 --policy.n_action_steps=20 --policy.pretrained_backbone_weights=null \
    --policy.device=cpu --policy.push_to_hub=false --steps="$STEPS" --save_freq="$STEPS" --log_freq=50 \
    --batch_size=8 --num_workers=0 "${TRACKING_OFF[@]}" --output_dir="$OUT/train"

echo "== 4/4 deploying the checkpoint on the simulated follower"
rm -rf "$OUT/eval"
"${DEPLOY[@]}" "${ROBOT[@]}" --policy.path="$OUT/train/checkpoints/last/pretrained_model" \
    "${RECORD[@]}" --dataset.repo_id="local/${PREFIX}_lite6_sim" --dataset.root="$OUT/eval" --dataset.num_episodes=1
echo "dataset: $OUT/data   checkpoint: $OUT/train/checkpoints/last/pretrained_model   policy run: $OUT/eval"
