# The "it learns" experiment of the agent issue: cartpole-balance from pixels with the
# paper's architecture, losses and optimisers, sized for a 2-core CPU (~70-100 min).
# Changes from the paper's scale, and why:
# - action_repeat 8 (paper: 4): halves the agent steps, and so the updates, per episode;
#   cartpole's slow dynamics are still controlled well at 8 (SAC-AE and PlaNet use 8).
# - batch_size 32 (paper: 128): an update costs ~1/4, so ~4x more updates fit the budget.
# - 12,000 agent steps (96,000 simulator steps, 96 episodes) instead of 500,000.
# - seed_updates 500 instead of 1000 at the end of the seed phase.
agent_name: alda
env:
  task: cartpole-balance
  action_repeat: 8
train:
  steps: 12000
  seed_steps: 1000
  seed_updates: 500
  batch_size: 32
  buffer_capacity: 100000
  eval_every: 1500
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 3000
  log_every: 250
  seed: 1
agent: {}
