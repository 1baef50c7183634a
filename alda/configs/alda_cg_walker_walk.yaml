# ALDA with critic gradients into the encoder (the appendix's ablation) on walker-walk.
# Every value as SAC+ALDA's walker_walk preset (docs/method.md); only the gradient path
# differs.
agent_name: alda_cg
env:
  task: walker-walk
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3
  image_size: 64  # the paper's frame size for every agent of the comparison
train:  # the comparison's protocol for every agent (docs/method.md, "Training protocol")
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
