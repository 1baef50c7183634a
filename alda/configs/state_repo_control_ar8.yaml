# RePo's time scale, control 2 of 2 (issue 59): the RePo state control at the cartpole
# comparison's action repeat, 8, with the release's updates per simulator step (100
# every 125 agent steps = every 1,000 simulator steps), over 128,000 simulator steps =
# 16,000 agent steps. The pair's table and cost: state_repo_control_ar2.yaml. Against
# state_repo_control (the same action repeat, 100 updates every 500 agent steps: a
# quarter of these updates), it has four times the updates.
#   MUJOCO_GL=egl alda train --config state_repo_control_ar8 --out runs/state_repo_ar8_s1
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
  checkpoint_every: 250
  log_every: 250
  seed: 1
  threads: 1
agent:
  train_every: 125
  train_steps: 100
speed:
  precision: auto  # bf16 where the CPU has it natively: RePo's whole update takes it
