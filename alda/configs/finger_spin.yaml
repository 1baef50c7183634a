# SAC+ALDA on finger-spin at the paper's scale (docs/method.md).
agent_name: alda
env:
  task: finger-spin
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3
  image_size: 64
train:
  steps: 500000
  seed_steps: 1000
  batch_size: 128
  buffer_capacity: 1000000
  eval_every: 10000
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 50000
agent:
  beta: 100.0
  num_latents: 12
  values_per_latent: 12
  quantization_weight: 0.01  # the release's finger-spin config turns the quantisation term on
