#!/usr/bin/env bash
# LeRobot 0.7's three inference engines driving the simulated Lite 6 with one MEAT checkpoint: the share of
# 20 Hz ticks whose work fits the 50 ms budget (lerobot-rollout's own cadence summary), and for the remote
# engine the server's time per request (its DEBUG log) and the client's round trip.
#
# Usage: benchmarks/lite6_inference_engines.sh CHECKPOINT [SECONDS]   (LeRobot 0.7 with its `remote` extra)
# The checkpoint must have been trained on the simulated follower with two 48x64 cameras, `side` and `front`
# (as tests/robots/lite6_follower/test_cli.py records them). Prints one markdown row per engine.
set -euo pipefail
CHECKPOINT=$(realpath "$1")
SECONDS_PER_RUN=${2:-10}
WORK=$(mktemp -d)
trap '[[ -z ${SERVER:-} ]] || kill "$SERVER" 2>/dev/null || true; rm -rf "$WORK"' EXIT
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HOME=$WORK/hf_home
KEYS='[joint1.pos, joint2.pos, joint3.pos, joint4.pos, joint5.pos, joint6.pos, gripper.pos]'
SEMANTICS=lite6_follower_joint_positions
CAMERAS='{side: {type: lite6_sim, width: 64, height: 48, fps: 20}, front: {type: lite6_sim, width: 64, height: 48, fps: 20}}'
IMAGE='shape: [48, 64, 3], dtype: uint8, kind: rgb, semantics: camera_hwc'
FEATURES="[{name: observation.state, shape: [7], dtype: float32, names: $KEYS, semantics: $SEMANTICS}, \
{name: observation.images.side, $IMAGE}, {name: observation.images.front, $IMAGE}]"
PORT=$(python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

rollout() {  # rollout NAME FLAGS...: one episode, its log in $WORK/NAME.log
    local name=$1
    shift
    lerobot-rollout --strategy.type=episodic --fps=20 --robot.type=lite6_follower --robot.backend=mujoco \
        "--robot.cameras=$CAMERAS" "$@" --dataset.repo_id="local/rollout_$name" --dataset.root="$WORK/$name" \
        --dataset.fps=20 --dataset.num_episodes=1 --dataset.episode_time_s="$SECONDS_PER_RUN" \
        --dataset.reset_time_s=0.5 "--dataset.single_task=move the arm" --dataset.push_to_hub=false \
        --play_sounds=false >"$WORK/$name.log" 2>&1 || echo "failed" >"$WORK/$name.failed"
}
row() {  # row NAME ENGINE: the cadence summary of $WORK/NAME.log as a table row (and the error of a failed run)
    local over error=""
    over=$(grep -o 'ticks over the 50.0 ms work budget: [0-9]*/[0-9]* ([0-9.]*%) — work mean [0-9.]* ms, worst [0-9.]* ms' \
        "$WORK/$1.log" | tail -1)
    [[ -f $WORK/$1.failed ]] && error=" (the rollout failed: $(grep -E 'ERROR|Error' "$WORK/$1.log" | tail -1 | sed 's/.*py:[0-9]* //'))"
    echo "| $2 | ${over#ticks over the 50.0 ms work budget: }$error |"
}

echo "| engine | ticks over the 50 ms budget (share), work mean and worst |"
echo "|---|---|"
rollout sync --inference.type=sync --policy.path="$CHECKPOINT"
row sync "sync"
rollout background --inference.type=rtc --inference.rtc.enabled=false --policy.path="$CHECKPOINT"
row background "rtc, rtc.enabled=false (background chunks)"

lerobot-policy-server --deployment=meat_lite6 "--semantics=$SEMANTICS" "--model.repo_or_path=$CHECKPOINT" \
    --model.device=cpu --robot_type=lite6_follower "--features=$FEATURES" --action_feature.name=action \
    --action_feature.shape=[7] --action_feature.dtype=float32 "--action_feature.names=$KEYS" \
    "--action_feature.semantics=$SEMANTICS" --execution.action_fps=20 --log_level=DEBUG \
    "--zenoh.listen_endpoints=[tcp/127.0.0.1:$PORT]" >"$WORK/server.log" 2>&1 &
SERVER=$!
for _ in $(seq 300); do grep -q "Policy server ready" "$WORK/server.log" && break; sleep 1; done
grep -q "Policy server ready" "$WORK/server.log" || { tail -20 "$WORK/server.log"; exit 1; }
rollout remote --inference.type=remote --inference.deployment=meat_lite6 "--inference.semantics=$SEMANTICS" \
    "--inference.endpoint=tcp/127.0.0.1:$PORT"
row remote "remote (lerobot-policy-server on loopback)"
kill "$SERVER"
wait "$SERVER" || true
python - "$WORK/server.log" "$WORK/remote.log" <<'EOF'
import re
import statistics
import sys

served = [float(m) * 1e3 for m in re.findall(r"type=MessageType\.\w*ACTION\w*.*?worker_s=([0-9.]+)",
                                              open(sys.argv[1]).read())]
if not served:  # the message type's spelling differs: every policy operation with a worker time
    served = [float(m) * 1e3 for m in re.findall(r"Policy operation .*?worker_s=([0-9.]+)", open(sys.argv[1]).read())]
trips = re.findall(r"turnaround mean/max=([0-9.]+)/([0-9.]+)s", open(sys.argv[2]).read())
print()
if served:
    p95 = f", p95 {statistics.quantiles(served, n=20)[18]:.1f} ms" if len(served) >= 20 else ""
    print(f"server time per request: median {statistics.median(served):.1f} ms{p95}, "
          f"max {max(served):.1f} ms over {len(served)} requests")
if trips:
    print(f"client round trip (last progress line): mean {float(trips[-1][0]) * 1e3:.1f} ms, "
          f"max {float(trips[-1][1]) * 1e3:.1f} ms")
EOF
