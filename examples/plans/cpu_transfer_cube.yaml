# CPU-scale plan: scripted Transfer Cube, the setup of examples/demo.sh (robot state + object pose, no
# camera, so training needs no ResNet and evaluation no rendering), 4 models x 3 seeds, 50 eval episodes.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_transfer_cube.yaml
# 2000 steps / batch 16 / dim 128 are the demo's values; cpu_calibration.yaml runs ACT at 4000 steps on the
# same setting to check whether more training lifts ACT's Transfer success
# (docs/benchmark_runs/cpu_2026-12-14_transfer_cube_4_models.md, "Calibration").
name: cpu_transfer_cube
description: ACT vs MEAT vs MEAT aux-free vs FLOP-matched dense ACT, scripted Transfer Cube, CPU scale
output_dir: outputs/experiments/cpu_transfer_cube
tasks: [transfer_cube]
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
  env_flags:                # the harness passes the dataset's observation (shadows included)
    visualization_height: 240
    visualization_width: 320
routing:
  enabled: true
  episodes: 5
chunk_error:               # held-out L1 error by chunk position (docs/chunk_error.md), on 20 scripted
  enabled: true            # episodes of seeds 200000..200019: disjoint from training (0..49) and eval
  episodes: 20
  seed: 200000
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
