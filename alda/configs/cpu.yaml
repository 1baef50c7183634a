# `alda train` with no arguments: a complete small experiment on a 2-core CPU in well
# under 15 minutes, no dataset needed (colour presets and videos are the built-in ones).
# Same agent and losses as the paper; smaller batch, fewer steps, coarser action repeat.
# Fifteen CPU minutes do not solve the task (the untrained agent's near-zero constant
# action already scores well on cartpole-balance); the run ends with the analysis of its
# last step (reconstructions, latent traversals, codebook usage, the critic's values) and
# a note on the learning preset and what it reached.
agent_name: alda
note: "This short run cannot solve cartpole-balance, and here an untrained agent's near-constant action already scores well, so early learning first scores lower. The learning preset takes 120 minutes of one CPU core; its seeds 1, 2 and 3 ended at 904, 926 and 829 (mean 886): alda train --config cartpole_balance_cpu (results: docs/results/earlier_experiments.md)."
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
  checkpoint_every: 500
  log_every: 100
  analysis_frames: 300
agent: {}
