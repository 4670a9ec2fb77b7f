# CPU-scale plan, both Table 1 tasks: cpu_transfer_cube.yaml plus scripted Insertion (same models, seeds,
# dims and eval protocol). 2 tasks x 4 models x 3 seeds = 24 runs.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_both_tasks.yaml
# The scripted Insertion policy reaches reward 4 in 49 of seeds 0-49 (docs/scripted_data.md); the dataset
# keeps every episode (only_success false), so 1 of its 50 demonstrations stops short of the pin.
# Ablations (optional; uncomment to add 3 runs per task each):
#   meat_no_aux:  {type: meat, flags: {load_balancing: none}}
#   meat_rmsnorm: {type: meat, flags: {norm_type: rmsnorm}}
name: cpu_both_tasks
description: ACT vs MEAT vs MEAT aux-free vs FLOP-matched dense ACT, scripted Transfer Cube and Insertion, CPU scale
output_dir: outputs/experiments/cpu_both_tasks
tasks: [transfer_cube, insertion]
seeds: [0, 1, 2]
observation:
  cameras: []               # state + object pose only (docs: the CPU-feasible setup)
  environment_state: true
dataset:
  num_episodes: 50
  seed: 0                   # episode i uses seed i: the scripted demos are the same for every model
  shadows: false            # nothing is rendered without cameras; kept false for speed if one is added
train:
  steps: 2000
  batch_size: 16
  num_workers: 0
  log_freq: 100
  device: cpu
eval:
  n_episodes: 50
  batch_size: 10
  seed: 100000              # lerobot-eval --seed, the same for every model and training seed, and far
                            # from the dataset's seeds 0..49 so evaluation episodes are unseen layouts
  env_type: aloha_fast
  episode_length: {transfer_cube: 400, insertion: 500}   # paper Table 9
  env_flags:                # the harness passes the dataset's observation (shadows included)
    visualization_height: 240
    visualization_width: 320
routing:
  enabled: true
  episodes: 5
# Common to every model: examples/demo.sh's dims (the paper's Table 11 scaled down: 512 -> 128 wide,
# ff 3200 -> 512, 4/7/4 layers -> 2/2/2, chunk 100 -> 50). No ImageNet weights offline.
policy_flags:
  dim_model: 128
  n_heads: 4
  dim_feedforward: 512
  n_encoder_layers: 2
  n_decoder_layers: 2
  n_vae_encoder_layers: 2
  chunk_size: 50
  n_action_steps: 50
  optimizer_lr: "1e-4"      # a string: PyYAML reads 1e-4 (no dot) as a string anyway
  pretrained_backbone_weights: null
models:
  act:
    type: act
  meat:
    type: meat              # 4 experts, top-2, 1 shared expert, aux loss (MEATConfig defaults)
  meat_aux_free:
    type: meat
    flags: {load_balancing: aux_free}
  dense_act:
    type: act
    flop_match: meat        # dim_feedforward = 512 * (top_k 2 + shared 1) = 1536
baseline: act
comparisons:
  - [meat, dense_act]       # specialisation, or just the extra active compute?
  - [meat, meat_aux_free]
