# CPU-scale image pilot: does MEAT's image path learn? Scripted Transfer Cube seen by the top camera at
# 120x160 (the cube is about 4x4 pixels there; docs/figures/vision_pilot_top_120x160_x3.png is a frame
# scaled x3) plus robot state, no object pose; ResNet18 from random weights (no ImageNet weights offline).
# The encoder then routes 4 x 5 = 20 image-feature tokens per frame besides the latent and state tokens.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_vision_pilot.yaml
# train.steps: the state-only plans' 2000 already takes ACT well above zero on Touch and Lift in both seeds
# (docs/benchmark_runs/cpu_2026-12-22_image_pilot.md), so it stays.
name: cpu_vision_pilot
description: ACT vs MEAT from the top camera at 120x160 + robot state, scripted Transfer Cube, CPU scale
output_dir: outputs/experiments/cpu_vision_pilot
tasks: [transfer_cube]
seeds: [0, 1, 2]
observation:
  cameras: [top]
  image_height: 120
  image_width: 160
  environment_state: false  # the cube's pose only from the image
dataset:
  num_episodes: 50
  seed: 0
  shadows: false            # rendered without shadows in recording and evaluation alike
train:
  steps: 2000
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
chunk_error:               # held-out L1 error by chunk position (docs/chunk_error.md) on 20 scripted
  enabled: true            # episodes of seeds 200000..200019, recorded with the same camera
  episodes: 20
  seed: 200000
routing:
  enabled: true             # usage_by_role.csv holds the encoder's image tokens apart from latent / state
  episodes: 5
policy_flags:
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
  meat:
    type: meat
  dense_act:
    type: act
    flop_match: meat        # dim_feedforward = 512 * (top_k 2 + shared 1) = 1536
baseline: act
comparisons:
  - [meat, dense_act]       # does routing add to the extra active compute?
  - [dense_act, act]        # does the extra active compute alone lower the error?
