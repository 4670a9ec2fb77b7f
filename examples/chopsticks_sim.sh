#!/usr/bin/env bash
# Table 4 (Chopsticks) on the simulated Lite 6, offline and on CPU, with LeRobot's own commands:
# lerobot-record with the scripted demonstrator as the leader -> lerobot-train MEAT -> deployment
# (lerobot-record --policy.path, or lerobot-rollout on LeRobot 0.5+; a trial logged per episode) ->
# lerobot-meat-trials report (Table 4, Fig. 12).
# The follower's --robot.episode_time_s / reset_time_s must equal the dataset's: the follower keeps the
# recording's episode schedule from them to place a new layout per episode.
set -euo pipefail
BIN=${BIN:-.venv/bin}
# The flag that keeps lerobot-train off experiment trackers: `--wandb.*` or `--trackio.*`, per LeRobot line.
read -ra TRACKING_OFF <<<"$("$BIN/python" -c 'from lerobot_meat.compat import tracking_off_flags; print(*tracking_off_flags())')"
OUT=${OUT:-outputs/chopsticks_sim}
EPISODES=${EPISODES:-4}                # scripted demonstrations (the paper: 50 real ones)
SECONDS_PER_EPISODE=${SECONDS_PER_EPISODE:-22}  # a scripted demonstration takes about 20.4 s
STEPS=${STEPS:-20}                     # training steps (the paper: 15,000)
DEPLOY_EPISODES=${DEPLOY_EPISODES:-2}  # deployment trials, one layout each (the paper: 20)
DEPLOY_SEED=${DEPLOY_SEED:-1000}       # deployment layouts start here: none of them was demonstrated
MODEL=${MODEL:-MEAT}
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HOME=${HF_HOME:-$OUT/hf_home}
CAMERAS='{side: {type: lite6_sim, width: 128, height: 96, fps: 20}, front: {type: lite6_sim, width: 128, height: 96, fps: 20}}'
ROBOT_ONE_LAYOUT=(--robot.type=lite6_follower --robot.backend=mujoco "--robot.cameras=$CAMERAS"
    --robot.scene=chopsticks)
ROBOT=("${ROBOT_ONE_LAYOUT[@]}" --robot.episode_time_s="$SECONDS_PER_EPISODE" --robot.reset_time_s=0)
DATASET=(--dataset.fps=20 --dataset.episode_time_s="$SECONDS_PER_EPISODE" --dataset.reset_time_s=0
    --dataset.push_to_hub=false --play_sounds=false
    "--dataset.single_task=Pick up each chopstick and put it into the cup.")
LEADER=(--teleop.type=lite6_leader --teleop.backend=mujoco --teleop.end_effector_input=trajectory
    --teleop.script=chopsticks)

# LeRobot 0.5+ runs a policy on a robot with lerobot-rollout, whose episodic strategy records as lerobot-record.
# Each wants the deployment dataset's name to start with what it is.
if [[ -x $BIN/lerobot-rollout ]]; then DEPLOY=("$BIN/lerobot-rollout" --strategy.type=episodic --fps=20) PREFIX=rollout
else DEPLOY=("$BIN/lerobot-record") PREFIX=eval; fi

echo "== 1/4 recording $EPISODES scripted demonstrations"
rm -rf "$OUT/data" "$OUT/demos.jsonl"
"$BIN/lerobot-record" "${ROBOT[@]}" --robot.trial_log="$OUT/demos.jsonl" --robot.trial_model=scripted \
    "${LEADER[@]}" "${DATASET[@]}" --dataset.repo_id=local/chopsticks_sim --dataset.root="$OUT/data" \
    --dataset.num_episodes="$EPISODES"

echo "== 2/4 training MEAT for $STEPS steps"
rm -rf "$OUT/train"
"$BIN/lerobot-train" --policy.type=meat --dataset.repo_id=local/chopsticks_sim --dataset.root="$OUT/data" \
    --dataset.video_backend=pyav --policy.dim_model=128 --policy.n_heads=4 --policy.dim_feedforward=256 \
    --policy.n_encoder_layers=2 --policy.n_decoder_layers=2 --policy.n_vae_encoder_layers=2 \
    --policy.chunk_size=20 --policy.n_action_steps=20 --policy.pretrained_backbone_weights=null \
    --policy.device=cpu --policy.push_to_hub=false --steps="$STEPS" --save_freq="$STEPS" --log_freq=10 \
    --batch_size=8 --num_workers=0 "${TRACKING_OFF[@]}" --output_dir="$OUT/train"

echo "== 3/4 deploying the checkpoint on $DEPLOY_EPISODES new layouts"
rm -rf "$OUT/eval" "$OUT/trials.jsonl"
CHECKPOINT="$OUT/train/checkpoints/last/pretrained_model"
TRIALS=(--robot.trial_log="$OUT/trials.jsonl" --robot.trial_model="$MODEL")
if [[ $PREFIX == rollout ]]; then
    # lerobot-rollout observes the arm before its first episode and drives it home between episodes, so the
    # follower cannot keep its layout-per-episode schedule in step: one layout (and trial) per command.
    for ((k = 0; k < DEPLOY_EPISODES; k++)); do
        "${DEPLOY[@]}" "${ROBOT_ONE_LAYOUT[@]}" --robot.scene_seed=$((DEPLOY_SEED + k)) "${TRIALS[@]}" \
            --policy.path="$CHECKPOINT" "${DATASET[@]}" --dataset.repo_id="local/${PREFIX}_chopsticks_sim" \
            --dataset.root="$OUT/eval/$k" --dataset.num_episodes=1
    done
else
    "${DEPLOY[@]}" "${ROBOT[@]}" --robot.scene_seed="$DEPLOY_SEED" "${TRIALS[@]}" --policy.path="$CHECKPOINT" \
        "${DATASET[@]}" --dataset.repo_id="local/${PREFIX}_chopsticks_sim" --dataset.root="$OUT/eval" \
        --dataset.num_episodes="$DEPLOY_EPISODES"
fi

echo "== 4/4 Table 4 and Fig. 12 (the scripted demonstrations' trials beside the policy's)"
cat "$OUT/demos.jsonl" "$OUT/trials.jsonl" > "$OUT/all_trials.jsonl"
"$BIN/lerobot-meat-trials" report --log="$OUT/all_trials.jsonl" --table=table4
"$BIN/lerobot-meat-trials" report --log="$OUT/all_trials.jsonl" --table=efforts
