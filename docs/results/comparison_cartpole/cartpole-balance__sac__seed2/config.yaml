agent_name: sac
note: ''
env:
  task: cartpole-balance
  action_repeat: 8
  frame_stack: 3
  image_size: 64
  colors: null
  videos: null
  intensity: 0.025
  train_suite: train
train:
  steps: 16000
  seed_steps: 1000
  seed_updates: 50
  batch_size: 64
  buffer_capacity: 100000
  eval_every: 2000
  eval_episodes: 10
  eval_suites:
  - train
  - color_hard
  - distracting_cs
  - color_easy
  - video_easy
  - video_hard
  shifted_eval_every: 4000
  suite_eval_every:
    color_easy: 16000
    video_easy: 16000
    video_hard: 16000
  eval_workers: 0
  eval_video: false
  checkpoint_every: 2000
  keep_checkpoints: 2
  save_buffer: true
  log_every: 250
  seed: 2
  device: auto
  deterministic: false
  threads: 1
  time_limit_min: 0.0
  analysis_frames: 0
speed:
  precision: auto
  compile: default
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
  num_latents: 12
