# CPU-scale plan: does a MEAT upcycled from a trained ACT beat training that ACT for as long again?
# Scripted Transfer Cube as cpu_transfer_cube.yaml (state + object pose, the same dims). Per seed, `act`
# trains train.steps from scratch; then, from its final checkpoint and for train.steps more steps each
# (a fresh optimizer in both):
#   act_continued   lerobot-train --policy.path=<act checkpoint>
#   meat_upcycled   lerobot-meat-upcycle (every expert from ACT's FFN, no shared expert: its actions at
#                   step 0 are exactly ACT's), then lerobot-train --policy.path=<upcycled checkpoint>
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_upcycling.yaml
# A FLOP-matched dense arm is left out: a dense ACT cannot start from the checkpoint at another FFN width
# without a choice of how to widen it, which would be a method of its own. docs/upcycling.md.
name: cpu_upcycling
description: ACT continued vs MEAT upcycled from the same ACT checkpoints, scripted Transfer Cube, CPU scale
output_dir: outputs/experiments/cpu_upcycling
tasks: [transfer_cube]
seeds: [0, 1, 2]
observation:
  cameras: []
  environment_state: true
dataset:
  num_episodes: 50
  seed: 0
  shadows: false
train:
  steps: 2000               # the ACT runs' steps, and the extra steps of both continuations
  batch_size: 16
  num_workers: 0
  log_freq: 100
  device: cpu
eval:
  n_episodes: 50
  batch_size: 10
  seed: 100000
  env_type: aloha_fast
  env_flags:
    visualization_height: 240
    visualization_width: 320
routing:
  enabled: true             # does routing specialize after upcycling, or stay near uniform?
  episodes: 5
chunk_error:                # held-out L1 error by chunk position (docs/chunk_error.md): finer than 50 rollouts
  enabled: true             # 20 scripted episodes of seeds 200000..200019, disjoint from training and eval
  episodes: 20
  seed: 200000
policy_flags:               # the ACT runs' dims; the continuations keep their checkpoint's
  dim_model: 128
  n_heads: 4
  dim_feedforward: 512
  n_encoder_layers: 2
  n_decoder_layers: 2
  n_vae_encoder_layers: 2
  chunk_size: 50
  n_action_steps: 50
  optimizer_lr: "1e-4"
  pretrained_backbone_weights: null
models:
  act:
    type: act
  act_continued:
    type: act
    start_from: act
  meat_upcycled:
    type: meat
    start_from: act
    flags: {n_shared_experts: 0}  # top-2 of 4 experts, each a copy of ACT's FFN; routers random
baseline: act_continued
