agent_name: sac_state
note: ''
env:
  task: ball_in_cup-catch
  action_repeat: 4
  frame_stack: 3
  image_size: 64
  colors: null
  videos: null
  intensity: 0.025
  train_suite: train
  observation: state
train:
  steps: 25000
  seed_steps: 1000
  seed_updates: 1000
  batch_size: 128
  buffer_capacity: 100000
  eval_every: 2500
  eval_episodes: 10
  eval_suites:
  - train
  shifted_eval_every: null
  suite_eval_every: {}
  eval_workers: 0
  eval_video: false
  checkpoint_every: 2500
  keep_checkpoints: 2
  save_buffer: true
  log_every: 250
  seed: 1
  device: auto
  deterministic: false
  threads: 1
  time_limit_min: 0.0
  analysis_frames: 0
speed:
  precision: fp32
  compile: 'off'
  channels_last_layers: []
agent:
  embedding_size: 256
  hidden_dim: 1024
  discount: 0.99
  actor_lr: 0.001
  actor_beta1: 0.9
  critic_lr: 0.001
  critic_beta1: 0.9
  alpha_lr: 0.0001
  alpha_beta1: 0.5
  init_temperature: 0.1
  log_std_min: -10.0
  log_std_max: 2.0
  actor_update_freq: 2
  target_update_freq: 2
  critic_tau: 0.01
  encoder_tau: 0.05
