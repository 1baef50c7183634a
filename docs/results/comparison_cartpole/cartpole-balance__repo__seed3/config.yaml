agent_name: repo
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
  seed: 3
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
  belief_size: 200
  state_size: 30
  hidden_size: 200
  batch_size: 50
  sequence_length: 50
  horizon: 15
  discount: 0.99
  lam: 0.95
  model_lr: 0.0003
  actor_lr: 8.0e-05
  value_lr: 8.0e-05
  beta_lr: 0.0001
  init_beta: 1.0e-05
  target_kl: 3.0
  kl_balance: 0.8333333333333334
  grad_clip: 100.0
  action_entropy: 0.0003
  train_every: 500
  train_steps: 100
