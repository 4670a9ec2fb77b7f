# MetaWorld MT10 at CPU scale: ACT, MEAT, the FLOP-matched dense ACT and MEAT aux-free trained on one dataset of
# all ten MT10 tasks (scripted expert demonstrations, state only, the mw_state env: no rendering), 3 seeds each,
# evaluated on every task; the reading is in docs/results.md ("Multi-task MetaWorld").
# Every model sees the same observation: MetaWorld's state and the task's one-hot code (dataset.task_code),
# because one frame of the state alone does not name the task (a pick-place episode's first frame is
# reach's; docs/metaworld.md).
#   lerobot-meat-experiment run --plan=examples/plans/cpu_metaworld_mt10.yaml
name: cpu_metaworld_mt10
description: ACT, MEAT, the FLOP-matched dense ACT and MEAT aux-free on MetaWorld MT10, state only, CPU scale
output_dir: outputs/experiments/cpu_metaworld_mt10
tasks: [mt10]
task_groups:
  mt10: [metaworld_reach, metaworld_push, metaworld_pick_place, metaworld_door_open, metaworld_drawer_open,
         metaworld_drawer_close, metaworld_button_press_topdown, metaworld_peg_insert_side,
         metaworld_window_open, metaworld_window_close]
seeds: [0, 1, 2]
observation:
  cameras: []
  environment_state: true
dataset:
  num_episodes: 50          # successful expert episodes per task
  seed: 0
  task_code: true
train:
  steps: 5000
  batch_size: 32
  num_workers: 0
  log_freq: 200
  device: cpu
eval:
  n_episodes: 50            # per task
  batch_size: 10
  seed: 100000
  env_type: mw_state
  env_flags:                # eval videos at a size that costs little to render on a CPU
    visualization_height: 96
    visualization_width: 96
chunk_error:
  enabled: true
  episodes: 10              # per task, seeds 200000..
  seed: 200000
routing:
  enabled: true
  episodes: 8
policy_flags:
  dim_model: 128
  n_heads: 4
  dim_feedforward: 512
  n_encoder_layers: 2
  n_decoder_layers: 2
  n_vae_encoder_layers: 2
  chunk_size: 20
  n_action_steps: 10
  optimizer_lr: "1e-4"
models:
  act:
    type: act
  meat:
    type: meat
  dense_act:
    type: act
    flop_match: meat        # dim_feedforward = 512 * (top_k 2 + shared 1) = 1536
  meat_aux_free:
    type: meat
    flags:
      load_balancing: aux_free
baseline: act
comparisons:
  - [meat, dense_act]
  - [meat, meat_aux_free]
