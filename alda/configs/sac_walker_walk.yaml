# Pixel SAC (the lower bound) on walker-walk at the paper's scale. Same SAC core and
# values as SAC+ALDA (docs/method.md: the authors' release), so the two differ only in
# the representation: ALDA's encoder and history encoder trained by the critic.
agent_name: sac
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
  num_latents: 12      # ALDA's encoder width (docs/method.md)
  embedding_size: 256  # ALDA's history-encoder width
  critic_lr: 0.001     # release: actor/critic Adam 1e-3
  encoder_tau: 0.05    # release
