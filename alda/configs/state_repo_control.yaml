# The RePo state control on cartpole-balance as scripts/state_repo_control.py (commit
# 4947df1) ran it by default: RePo on the 5 state numbers (agents/repo_state.yaml), the
# pixel comparison's schedule: action repeat 8, 1,000 random-action steps, a burst of 100
# updates every 500 agent steps from step 1,000, 16,000 agent steps, the mean action
# evaluated every 2,000 steps over 10 episodes, seed 1, one thread.
# `agent.train_every=125` gives the release's updates per simulator step instead.
# Results of the script: docs/results/state_repo_control/.
task_preset: cartpole_balance
agent_name: repo_state
env:
  action_repeat: 8
train:
  steps: 16000
  seed_steps: 1000
  buffer_capacity: 100000
  eval_every: 2000
  eval_episodes: 10
  checkpoint_every: 500
  log_every: 500
  seed: 1
  threads: 1
agent:
  train_every: 500
  train_steps: 100
