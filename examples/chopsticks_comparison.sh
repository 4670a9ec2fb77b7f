#!/usr/bin/env bash
# Table 4 (Chopsticks) at CPU scale on the simulated Lite 6: ACT vs MEAT, several training seeds, through
# LeRobot's own commands (docs/real_robot.md, "ACT vs MEAT at CPU scale").
# What the policies see: the arm's 7 values plus the rods' axis end points (`--robot.scene_state=true`,
# simulation only) and one 24x32 front image. ACT needs an image or an environment state, and a robot's float
# features all go into `observation.state`, so the image is the small one that keeps the ResNet cheap on a CPU.
#   BIN=.venv/bin bash examples/chopsticks_comparison.sh [record] [train] [deploy] [report]   (default: all)
# Every stage skips what is complete, writes under a temporary name first and checks its counts before it
# renames, so an interrupted stage leaves nothing that looks finished; run it again to go on. The settings are
# stamped into $OUT/settings: going on with other settings is refused (use another OUT).
set -euo pipefail
BIN=${BIN:-.venv/bin}
# The flag that keeps lerobot-train off experiment trackers: `--wandb.*` or `--trackio.*`, per LeRobot line.
read -ra TRACKING_OFF <<<"$("$BIN/python" -c 'from lerobot_meat.compat import tracking_off_flags; print(*tracking_off_flags())')"
OUT=${OUT:-outputs/chopsticks_comparison}
EPISODES=${EPISODES:-50}              # scripted demonstrations, layouts 0..EPISODES-1
DEMO_SECONDS=${DEMO_SECONDS:-24}      # a scripted demonstration takes about 20.4 s
STEPS=${STEPS:-2000}                  # training steps: the other CPU plans' (examples/plans)
SEEDS=${SEEDS:-0 1 2}                 # training seeds
MODELS=${MODELS:-act meat}
TRIALS=${TRIALS:-20}                  # deployment trials per run, one layout each (the paper: 50 per model)
DEPLOY_SECONDS=${DEPLOY_SECONDS:-30}  # one trial's time limit
DEPLOY_SEED=${DEPLOY_SEED:-1000}      # deployment layouts DEPLOY_SEED..: none was demonstrated
ROUTING_EPISODES=${ROUTING_EPISODES:-5}  # demos replayed for MEAT's routing (the plans' 5); a report that
                                         # exists is kept: delete $OUT/routing to redo it with another count
STAGES=("$@")
[[ ${#STAGES[@]} -gt 0 ]] || STAGES=(record train deploy report)
for stage in "${STAGES[@]}"; do
    case $stage in record | train | deploy | report) ;;
        *) echo "unknown stage '$stage': use record, train, deploy and/or report" >&2; exit 2 ;; esac
done
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HOME=${HF_HOME:-$OUT/hf_home}
TASK="Pick up each chopstick and put it into the cup."
CAMERAS='{front: {type: lite6_sim, width: 32, height: 24, fps: 20}}'

mkdir -p "$OUT"
settings="EPISODES=$EPISODES DEMO_SECONDS=$DEMO_SECONDS STEPS=$STEPS TRIALS=$TRIALS DEPLOY_SECONDS=$DEPLOY_SECONDS DEPLOY_SEED=$DEPLOY_SEED"
if [[ -f $OUT/settings ]] && [[ $(cat "$OUT/settings") != "$settings" ]]; then
    echo "$OUT was made with $(cat "$OUT/settings"), not $settings: use another OUT" >&2; exit 2
fi
echo "$settings" > "$OUT/settings"

wants() { [[ " ${STAGES[*]} " == *" $1 "* ]]; }
robot_flags() {  # ROBOT: the follower with the scene; $1 trial log, $2 model label, $3 seed, $4 episode length
    ROBOT=(--robot.type=lite6_follower --robot.backend=mujoco "--robot.cameras=$CAMERAS" --robot.scene=chopsticks
        --robot.scene_state=true "--robot.trial_log=$1" "--robot.trial_model=$2" "--robot.trial_seed=$3"
        --robot.reset_time_s=0)
    [[ -z ${4:-} ]] || ROBOT+=("--robot.episode_time_s=$4")
}
dataset_flags() {  # DATASET: $1 root, $2 repo id, $3 episodes, $4 seconds each
    DATASET=("--dataset.root=$1" "--dataset.repo_id=$2" "--dataset.num_episodes=$3" "--dataset.episode_time_s=$4"
        --dataset.fps=20 --dataset.reset_time_s=0 --dataset.push_to_hub=false --play_sounds=false
        "--dataset.single_task=$TASK")  # images as video: LeRobot 0.4's --dataset.video=false drops cameras
}
model_label() { case $1 in act) echo ACT ;; meat) echo MEAT ;; *) echo "$1" ;; esac; }
expect_lines() {  # $1 file, $2 count: a stage stopped early (from the keyboard, say) exits 0 with fewer
    local lines
    lines=$(wc -l < "$1")
    [[ $lines -eq $2 ]] || { echo "$1 has $lines trials, not $2: not renamed, run the stage again" >&2; exit 1; }
}

if wants record && [[ ! -d $OUT/data ]]; then
    echo "== recording $EPISODES scripted demonstrations"
    rm -rf "$OUT/data.partial" "$OUT/demos.jsonl.partial"
    robot_flags "$OUT/demos.jsonl.partial" scripted 0 "$DEMO_SECONDS"
    dataset_flags "$OUT/data.partial" local/chopsticks "$EPISODES" "$DEMO_SECONDS"
    "$BIN/lerobot-record" "${ROBOT[@]}" "${DATASET[@]}" --teleop.type=lite6_leader --teleop.backend=mujoco \
        --teleop.end_effector_input=trajectory --teleop.script=chopsticks
    expect_lines "$OUT/demos.jsonl.partial" "$EPISODES"
    "$BIN/python" - "$OUT/data.partial/meta/info.json" "$EPISODES" <<'EOF'
import json, sys
info = json.load(open(sys.argv[1]))
shapes = {key: tuple(feature["shape"]) for key, feature in info["features"].items()}
expected = {"observation.state": (19,), "action": (7,), "observation.images.front": (24, 32, 3)}
wrong = {key: shapes.get(key) for key, shape in expected.items() if shapes.get(key) != shape}
if wrong or info["total_episodes"] != int(sys.argv[2]):
    sys.exit(f"{sys.argv[1]}: {info['total_episodes']} episodes, features {wrong} (expected {expected})")
EOF
    mv "$OUT/demos.jsonl.partial" "$OUT/demos.jsonl"
    mv "$OUT/data.partial" "$OUT/data"
fi

if wants train; then
    for model in $MODELS; do for seed in $SEEDS; do
        run=$OUT/train/$model/seed_$seed
        [[ ! -d $run ]] || continue
        echo "== training $model seed $seed for $STEPS steps"
        rm -rf "$run.partial"
        "$BIN/lerobot-train" --policy.type="$model" --dataset.repo_id=local/chopsticks --dataset.root="$OUT/data" \
            --dataset.video_backend=pyav \
            --policy.dim_model=128 --policy.n_heads=4 --policy.dim_feedforward=512 --policy.n_encoder_layers=2 \
            --policy.n_decoder_layers=2 --policy.n_vae_encoder_layers=2 --policy.chunk_size=20 \
            --policy.n_action_steps=20 --policy.optimizer_lr=1e-4 --policy.pretrained_backbone_weights=null \
            --policy.device=cpu --policy.push_to_hub=false --seed="$seed" --steps="$STEPS" --save_freq="$STEPS" \
            --batch_size=16 --num_workers=0 --log_freq=100 "${TRACKING_OFF[@]}" --output_dir="$run.partial"
        mv "$run.partial" "$run"
    done; done
fi

if wants deploy; then
    # LeRobot 0.5+ deploys with lerobot-rollout, which drives the arm home between episodes outside the
    # follower's layout schedule: one layout (and trial) per command there, all trials in one command here.
    if [[ -x $BIN/lerobot-rollout ]]; then DEPLOY=("$BIN/lerobot-rollout" --strategy.type=episodic --fps=20) PREFIX=rollout
    else DEPLOY=("$BIN/lerobot-record") PREFIX=eval; fi
    for model in $MODELS; do for seed in $SEEDS; do
        run=$OUT/train/$model/seed_$seed
        log=$run/trials.jsonl  # inside the run: retraining it (deleting the run) drops its trials too
        [[ ! -f $log ]] || continue
        echo "== deploying $model seed $seed on $TRIALS layouts"
        checkpoint=$run/checkpoints/last/pretrained_model
        root=$OUT/deploy/$model/seed_$seed
        rm -rf "$log.partial" "$root"
        if [[ $PREFIX == rollout ]]; then
            for ((k = 0; k < TRIALS; k++)); do
                robot_flags "$log.partial" "$(model_label "$model")" "$seed" ""
                dataset_flags "$root/$k" "local/${PREFIX}_chopsticks" 1 "$DEPLOY_SECONDS"
                "${DEPLOY[@]}" "${ROBOT[@]}" --robot.scene_seed=$((DEPLOY_SEED + k)) --policy.path="$checkpoint" \
                    "${DATASET[@]}"
            done
        else
            robot_flags "$log.partial" "$(model_label "$model")" "$seed" "$DEPLOY_SECONDS"
            dataset_flags "$root" "local/${PREFIX}_chopsticks" "$TRIALS" "$DEPLOY_SECONDS"
            "${DEPLOY[@]}" "${ROBOT[@]}" --robot.scene_seed="$DEPLOY_SEED" --policy.path="$checkpoint" "${DATASET[@]}"
        fi
        expect_lines "$log.partial" "$TRIALS"
        mv "$log.partial" "$log"
    done; done
fi

if wants report; then
    logs=("$OUT/demos.jsonl")
    for model in $MODELS; do for seed in $SEEDS; do
        log=$OUT/train/$model/seed_$seed/trials.jsonl
        [[ -f $log ]] || { echo "$log is missing: run the train and deploy stages first" >&2; exit 1; }
        logs+=("$log")
    done; done
    cat "${logs[@]}" > "$OUT/all_trials.jsonl.partial"
    mv "$OUT/all_trials.jsonl.partial" "$OUT/all_trials.jsonl"
    "$BIN/lerobot-meat-trials" report --log="$OUT/all_trials.jsonl" --table=table4
    "$BIN/lerobot-meat-trials" report --log="$OUT/all_trials.jsonl" --table=efforts
    # MEAT's routing on the demonstrations, against their grasp-cycle phases (reach/hold for each rod): the
    # recording has no phase column, the gripper's open/close switches mark the phases.
    if [[ " $MODELS " == *" meat "* ]]; then for seed in $SEEDS; do
        routing=$OUT/routing/meat/seed_$seed
        [[ ! -f $routing/table3.json ]] || continue
        rm -rf "$routing.partial"
        "$BIN/lerobot-meat-routing" --policy.path="$OUT/train/meat/seed_$seed/checkpoints/last/pretrained_model" \
            --dataset.root="$OUT/data" --dataset.repo_id=local/chopsticks --dataset.gripper_phases=true \
            --dataset.video_backend=pyav --episodes="$ROUTING_EPISODES" --output_dir="$routing.partial" \
            --progress=false
        rm -rf "$routing"
        mv "$routing.partial" "$routing"
    done; fi
fi
