# The comparison's protocol at the paper's scale, the same for every agent (docs/method.md,
# "Training protocol"); the task presets of the paper's four tasks start from it
# (`base: paper`) and name their task.
env:
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3
  image_size: 64  # the paper's frame size for every agent of the comparison
train:
  steps: 500000
  seed_steps: 1000
  batch_size: 128
  buffer_capacity: 1000000
  eval_every: 10000
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 50000
