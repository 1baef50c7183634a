# The SAC state control on ball_in_cup-catch at the ball_in_cup comparison's protocol
# (tasks/ball_in_cup_catch_cpu.yaml: action repeat 4, 25,000 agent steps, a seed burst of
# 1,000 updates, evaluation every 2,500 steps, checkpoints every 2,500, seed 1), with SAC
# on the 8 state numbers (agents/sac_state.yaml) and the train suite only: the other
# suites change what a camera sees. Written from the paper-scale task preset because the
# CPU one's suite_eval_every names suites a state run has not (a merge cannot drop them).
task_preset: ball_in_cup_catch
agent_name: sac_state
env:
  action_repeat: 4
train:
  steps: 25000
  seed_updates: 1000
  buffer_capacity: 100000
  eval_every: 2500
  checkpoint_every: 2500
  log_every: 250
  seed: 1
  time_limit_min: 0
