# Calibration for the CPU-scale plans: cpu_transfer_cube's four models on scripted Transfer Cube at twice
# the training budget of cpu_transfer_cube.yaml (4000 steps instead of 2000), its setting otherwise, to see
# whether more steps lift ACT's Transfer success from the ~6% it reaches at 2000, and whether MEAT's
# difference to ACT changes once the final stage is learned at all (and against the FLOP-matched dense ACT).
# ACT ran first (seeds 0-1), MEAT and ACT seed 2 later, then the dense ACT, then MEAT with aux-free
# balancing. Seeds 3-4 were added later and run one at a time for every model (with --only). Seeds 5-6 were
# registered on 2026-12-14, before running, for MEAT, ACT and the dense ACT only
# (docs/benchmark_runs/cpu_2026-12-14_transfer_cube_4_models.md says which
# finished; MEAT aux-free seeds 5-6 are listed by the seed list but not part of that registration). Each run
# is started like this:
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/cpu_calibration.yaml \
#       --only='[transfer_cube/act/seed_0]'
# The plan records its own dataset (the same seeds 0..49, so the same layouts; trajectories recorded before the
# lockstep runner differ slightly, docs/scripted_data.md). To compare on exactly cpu_transfer_cube's
# demonstrations, link its dataset first:
#   mkdir -p outputs/experiments/cpu_calibration/data
#   ln -s ../../cpu_transfer_cube/data/transfer_cube outputs/experiments/cpu_calibration/data/transfer_cube
# The 2000-step reference is cpu_transfer_cube.
# Results: docs/benchmark_runs/cpu_2026-12-14_transfer_cube_4_models.md.
name: cpu_calibration
description: ACT, MEAT, MEAT aux-free and dense ACT at 4000 steps on scripted Transfer Cube (cpu_transfer_cube's setting otherwise), calibration
output_dir: outputs/experiments/cpu_calibration
tasks: [transfer_cube]
seeds: [0, 1, 2, 3, 4, 5, 6]
observation:
  cameras: []
  environment_state: true
dataset:
  num_episodes: 50
  seed: 0
  shadows: false
train:
  steps: 4000
  batch_size: 16
  num_workers: 0
  log_freq: 100
  device: cpu
eval:
  n_episodes: 50
  batch_size: 10
  seed: 100000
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
