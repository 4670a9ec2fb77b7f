# GPU-scale plan with the paper's settings (Tables 9 and 11), ready for one CUDA GPU; NOT run yet.
#   .venv/bin/python -m lerobot_meat.experiments run --plan=examples/plans/gpu_paper.yaml
# Observation: one 480x640 top camera + robot state (no object pose), ResNet18 with ImageNet weights
# (pretrained_backbone_weights left at its default, so the first run needs the torchvision weights cached
# or Hub/Internet access). Transformer: dim 512, 8 heads, ff 3200, 4 encoder / 7 decoder / 4 VAE-encoder
# layers, latent 32, KL weight 10, dropout 0.1, chunk 100 (MEATConfig's defaults, set explicitly here so the
# ACT baselines get the same dims: ACTConfig's n_decoder_layers default is 1).
# Training: Table 9 gives, for the transformer models on Transfer Cube / Insertion, batch 32, lr 3e-5 and 2500
# epochs (its other column group, batch 64 / lr 5e-5, is read here as the non-transformer baselines).
# Epochs -> steps, assuming the paper trains with the original ACT code's loop (tonyzhaozh/act), whose
# EpisodicDataset has one item per *episode* (a random start frame each time), so an epoch over 50 demos (40 after its 80/20
# split) at batch 32 is 2 optimizer steps, and 2500 epochs are 5000 steps (100k samples; its section 4.2's
# ~40 min per ACT run on an RTX 4080 fits that scale, not the 1.56M steps that one epoch = one pass over
# 50 x 400 frames would give). This reading is an inference from the code the paper builds on, not stated in
# the paper: steps 5000 below. lerobot-train samples frames uniformly, so 5000 steps x 32 = 160k samples.
# If that proves too short, the other reading's budget (lerobot-train's default 100k steps) is 20x the cost.
#
# Cost ESTIMATE (not measured): 2 tasks x 4 models x 3 seeds = 24 training runs x 5000 steps.
# Per step at batch 32: ResNet18 at 480x640 ~11 GFLOP forward per image (1.8 GFLOP at 224x224 x 6.1 pixels);
# MEAT's transformer ~2 x 11M active params/layer x (4 x 302 encoder + 7 x 100 decoder + 4 x 102 VAE tokens)
# ~ 50 GFLOP; x3 for forward+backward, x32 samples ~ 6 TFLOP per step. At an assumed 10-15 TFLOP/s
# effective in fp32 on an H100 that is 0.4-0.6 s/step, plus video decoding of 32 frames per step, so assume
# 0.4-1.2 s/step: 35-100 min per run, 13-40 GPU-hours for the 24 runs (ACT and dense ACT are cheaper than
# MEAT). Evaluation: 24 x 50 rollouts x 400-500 steps with 480x640 rendering on CPU (aloha_fast), order
# 0.5-1 h per run on 16 cores, i.e. about as much again. Re-derive from a measured s/step
# (e.g. --only='[transfer_cube/meat/seed_0]' with train.steps: 200) before booking the machine.
name: gpu_paper
description: MEAT paper protocol (Tables 1/3/9/11), ALOHA Transfer Cube and Insertion, one top camera
output_dir: outputs/experiments/gpu_paper
tasks: [transfer_cube, insertion]
seeds: [0, 42, 100]
observation:
  cameras: [top]
  image_height: 480
  image_width: 640
  environment_state: false
dataset:
  num_episodes: 50          # ACT's scripted sim datasets have 50 episodes
  seed: 0
  shadows: true             # frames equal gym-aloha's
train:
  steps: 5000              # Table 9's 2500 epochs in the original ACT code's epochs (see header)
  batch_size: 32            # Table 9, transformer models
  num_workers: 4
  log_freq: 200
  device: cuda
eval:
  n_episodes: 50            # 50 rollouts per seed (Table 1)
  batch_size: 10
  seed: 100000
  env_type: aloha_fast      # gym-aloha's physics and rewards, renders only the top camera
  episode_length: {transfer_cube: 400, insertion: 500}   # Table 9
  device: cuda
routing:
  enabled: true
  episodes: 10
timeout_s: 43200            # 12 h per command at most
# On a Ray cluster (docs/ray.md): run ... --executor.type=ray --executor.ray_address=HEAD:6379
# --output_dir=/mnt/shared/DIR, or set it here (each --executor.* flag given still overrides its field):
# executor: {type: ray, ray_address: "HEAD:6379", gpus_per_run: 1, cpus_per_run: 8}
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
  chunk_size: 100
  n_action_steps: 100
  optimizer_lr: "3e-5"      # Table 9
  optimizer_lr_backbone: "3e-5"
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
  # Ablations (paper section 6), optional:
  # meat_no_aux:   {type: meat, flags: {load_balancing: none}}
  # meat_rmsnorm:  {type: meat, flags: {norm_type: rmsnorm}}
  # meat_resnet34: {type: meat, flags: {vision_backbone: resnet34, pretrained_backbone_weights: ResNet34_Weights.IMAGENET1K_V1}}
baseline: act
comparisons:
  - [meat, dense_act]
  - [meat, meat_aux_free]
