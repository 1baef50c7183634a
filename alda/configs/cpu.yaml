# `alda train` with no arguments: a complete small experiment on a 2-core CPU in well
# under 15 minutes, no dataset needed (colour presets and videos are the built-in ones).
# Same agent and losses as the paper; smaller batch, fewer steps, coarser action repeat.
agent_name: alda
env:
  task: cartpole-balance
  action_repeat: 8
train:
  steps: 1500
  seed_steps: 500
  seed_updates: 100
  batch_size: 32
  buffer_capacity: 100000
  eval_every: 500
  eval_episodes: 2
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 500
  log_every: 100
agent: {}
