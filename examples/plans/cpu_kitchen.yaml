# CPU-scale plan: scripted Franka Kitchen (D4RL's "complete" task set in order: microwave, kettle, light
# switch, slide cabinet), robot joints + object joints, no camera, 4 models x 3 seeds, 50 eval episodes.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_kitchen.yaml
# D4RL's partial/mixed task set (microwave, kettle, bottom burner, light switch) instead: set the dataset's
# `subtasks: partial` (marked below), with another output_dir; the eval env's `tasks_to_complete` follows it.
# The Kitchen env rewards the number of subtasks completed, so the stage table's columns are p1..p4.
# Dims, steps and batch are cpu_transfer_cube.yaml's; docs/kitchen.md says what is measured and what is not.
name: cpu_kitchen
description: ACT vs MEAT vs MEAT aux-free vs FLOP-matched dense ACT, scripted Franka Kitchen, CPU scale
output_dir: outputs/experiments/cpu_kitchen
tasks: [franka_kitchen]
seeds: [0, 1, 2]
observation:
  cameras: []               # state only: 9 joint positions + 21 object joint positions
  environment_state: true
dataset:
  num_episodes: 50
  seed: 0                   # episode i uses seed i (the seed draws the kitchen's observation noise)
  shadows: false
  # subtasks: partial         # the partial set's demonstrations (default: complete)
train:
  steps: 2000
  batch_size: 16
  num_workers: 0
  log_freq: 100
  device: cpu
eval:
  n_episodes: 50
  batch_size: 10
  seed: 100000              # far from the dataset's seeds 0..49
  env_type: franka_kitchen
  env_flags:
    visualization_height: 240
    visualization_width: 320
routing:
  enabled: true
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
  meat_aux_free:
    type: meat
    flags: {load_balancing: aux_free}
  dense_act:
    type: act
    flop_match: meat
baseline: act
comparisons:
  - [meat, dense_act]
  - [meat, meat_aux_free]
