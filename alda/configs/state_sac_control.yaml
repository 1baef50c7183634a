# The SAC state control on cartpole-balance as scripts/state_sac_control.py (commit
# 4947df1) ran it by default: SAC on the 5 state numbers (agents/sac_state.yaml), action
# repeat 4, 1,000 random-action steps, then one update per step with batches of 128 (no
# seed burst), 8,000 agent steps, the mean action evaluated every 1,000 steps over 5
# episodes, seed 0. Results of the script: docs/results/state_sac_control.log.
task_preset: cartpole_balance
agent_name: sac_state
env:
  action_repeat: 4
train:
  steps: 8000
  seed_steps: 1000
  seed_updates: 0
  batch_size: 128
  buffer_capacity: 100000
  eval_every: 1000
  eval_episodes: 5
  checkpoint_every: 1000
  log_every: 250
  seed: 0
