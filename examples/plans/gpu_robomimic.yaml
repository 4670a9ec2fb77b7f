# GPU-scale plan for the paper's Table 2: RoboMimic Tool Hang and Transport, proficient-human demos; NOT run yet.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/gpu_robomimic.yaml
# Needs the `robomimic` extra and robomimic's v1.5 ph low-dim files (docs/robomimic.md says how to get them);
# the dataset stage converts them (lerobot-meat-convert --format=robomimic), re-rendering agentview at 480x640
# from the states. Observation: one 480x640 agentview camera + the per-arm end-effector state, as the paper's
# Table 2 ("agent view 480x640"); no object state. ResNet18 with ImageNet weights (the default, so the
# torchvision weights must be cached or reachable), dims of Table 11 as in gpu_paper.yaml.
# Training (Table 9): batch 32, lr 3e-5, 150 demos, 4000 epochs, chunk 20 (Tool Hang) / 100 (Transport),
# episode 700 / 600. Epochs -> steps read as in gpu_paper.yaml (the original ACT code's loop: one sample per
# episode per epoch, 80/20 split): 120 training demos / batch 32 = 4 steps per epoch, 4000 epochs = 16000
# steps. This is an inference from the code the paper builds on, not stated in the paper.
# Table 2's "highest | average": success_summary "seeds" = the best seed's and the mean over seeds of the
# final checkpoint's success (50 rollouts each). The other reading, RoboMimic's ("checkpoints": per seed the
# best and the mean over checkpoints evaluated during training, averaged over seeds), is one line below;
# with eval.every: 4000 it evaluates 4 checkpoints per run, 4x the evaluation cost.
#
# Cost ESTIMATE from times measured on the shared 2-core CPU build machine under load (docs/robomimic.md,
# benchmarks/robomimic_speed.py): env step with agentview 480x640 (software rendering) 0.23 s Tool Hang,
# 0.29 s Transport (physics alone 0.02 / 0.04 s); reset ~2 s; conversion re-rendering agentview 480x640
# from states 2.4 / 1.5 frames/s in one thread, writing included.
# - Conversion: 150 demos x ~500 frames = ~75k frames per task: ~9 h (Tool Hang) / ~14 h (Transport) in
#   one thread; 12-16 workers (dataset.num_workers) on a 16-core machine should bring that near 1 h each if
#   rendering scales over cores (not measured: the 2 shared cores here showed no gain from 2 workers). Once
#   per task.
#   Disk: frames are PNGs in the parquet files, 0.29 MB (Tool Hang) / 0.34 MB (Transport) per 480x640
#   frame measured here, ~22 / ~25 GB per task: both datasets and the 24 checkpoints fit a 64 GiB disk.
# - Training: 2 tasks x 4 models x 3 seeds = 24 runs x 16000 steps; at the 0.4-1.2 s/step at batch 32
#   estimated in gpu_paper.yaml (480x640, ResNet18; Tool Hang's chunk 20 is cheaper) that is 1.8-5.3 h per
#   run, 43-128 GPU-hours in all.
# - Evaluation: 50 rollouts x 700 / 600 steps = 35k / 30k env steps per run: with software rendering
#   2.2 h (Tool Hang) / 2.4 h (Transport) of env time per run, ~55 h for the 24 runs in one process; the
#   10 envs in their own processes (use_async_envs, 16 cores) divide that by up to 10 (~6 h). With
#   MUJOCO_GL=egl on the NVIDIA GPU rendering runs on the GPU and a step should approach the physics-only
#   0.02-0.04 s (not measured here: no GPU).
# Re-measure s/step with --only='[tool_hang/meat/seed_0]' and train.steps: 200 before booking the machine.
name: gpu_robomimic
description: MEAT paper Table 2, RoboMimic Tool Hang and Transport (ph), agentview 480x640
output_dir: outputs/experiments/gpu_robomimic
tasks: [tool_hang, transport]
seeds: [0, 42, 100]
observation:
  cameras: [agentview]
  image_height: 480
  image_width: 640
  environment_state: false
dataset:
  source:                   # robomimic's v1.5 proficient-human low-dim files (200 demos each)
    tool_hang: datasets/tool_hang/ph/low_dim_v15.hdf5
    transport: datasets/transport/ph/low_dim_v15.hdf5
  filter_key: train         # robomimic's training split ...
  num_episodes: 150         # ... of which the first 150 (Table 9: 150 demos)
  num_workers: 12           # conversion threads (see the header: whether rendering scales is not measured)
train:
  steps: 16000              # Table 9's 4000 epochs in the original ACT code's epochs (see header)
  batch_size: 32            # Table 9
  num_workers: 8
  log_freq: 200
  device: cuda
  flags: ["--dataset.video_backend=pyav"]
eval:
  n_episodes: 50            # 50 rollouts per seed
  batch_size: 10
  seed: 100000
  env_type: robomimic
  episode_length: {tool_hang: 700, transport: 600}   # Table 9
  env_flags: {visualization_height: 240, visualization_width: 320}
  flags: ["--eval.use_async_envs=true"]   # the 10 envs in their own processes
  device: cuda
  # every: 4000             # with success_summary: checkpoints
success_summary: seeds      # or: checkpoints (RoboMimic's reporting; needs eval.every)
routing:
  enabled: true
  episodes: 10
timeout_s: 43200            # 12 h per command at most
policy_flags:
  dim_model: 512
  n_heads: 8
  dim_feedforward: 3200
  n_encoder_layers: 4
  n_decoder_layers: 7
  n_vae_encoder_layers: 4
  latent_dim: 32
  kl_weight: 10.0
  dropout: 0.1
  optimizer_lr: "3e-5"      # Table 9
  optimizer_lr_backbone: "3e-5"
task_policy_flags:          # Table 9: chunk size per task
  tool_hang: {chunk_size: 20, n_action_steps: 20}
  transport: {chunk_size: 100, n_action_steps: 100}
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
    flop_match: meat        # dim_feedforward = 3200 * 3 = 9600
baseline: act
comparisons:
  - [meat, dense_act]
  - [meat, meat_aux_free]
