# The "it learns" experiment of the agent issue: cartpole-balance from pixels with the
# paper's architecture, losses, optimisers and action repeat (4), sized for a 2-core CPU
# (about 60-70 minutes). Changes from the paper's scale, and why:
# - batch_size 32 (paper: 128): an update costs ~1/4 (0.25 s instead of ~0.9 s here), so
#   ~4x more updates fit the time budget; updates, not samples, are the bottleneck.
# - 10,000 agent steps (40,000 simulator steps, 40 episodes) instead of 500,000.
# - seed_updates 500 instead of 1000 at the end of the seed phase.
# - evaluation every 2,500 steps (10 episodes per suite, mean action): one round on three
#   suites costs ~3 minutes of this budget.
# (A first attempt at action repeat 8 plateaued near 300; see docs/results/README.md.)
agent_name: alda
env:
  task: cartpole-balance
  action_repeat: 4
train:
  steps: 10000
  seed_steps: 1000
  seed_updates: 500
  batch_size: 32
  buffer_capacity: 100000
  eval_every: 2500
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 2500
  log_every: 250
  seed: 1
agent: {}
