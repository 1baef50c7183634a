# The first cartpole experiment's third run (docs/results): as many updates as 120 minutes of a
# 2-core CPU allow. Method, task, action repeat (4) and batch (32) as in
# cartpole_balance_cpu_fast.yaml; what differs and why:
# - seed_updates 1000: the release's burst of updates when the seed phase ends (the
#   earlier runs used 500).
# - eval_every 5000: an evaluation round (three suites, ten episodes each) takes about two
#   minutes of the budget, in which nothing trains; five rounds instead of nine.
# - time_limit_min 112: the run stops at the first episode end past 112 minutes of
#   training wall-clock, then evaluates that step and checkpoints (about 3 minutes), so it
#   ends inside 120 minutes whatever this shared VM's speed. steps is only a ceiling.
agent_name: alda
env:
  task: cartpole-balance
  action_repeat: 4
train:
  steps: 40000
  seed_steps: 1000
  seed_updates: 1000
  batch_size: 32
  buffer_capacity: 100000
  eval_every: 5000
  eval_episodes: 10
  eval_workers: 2
  checkpoint_every: 2500
  log_every: 250
  seed: 1
  time_limit_min: 112
speed:
  precision: auto  # bf16 where the CPU has it natively (as the Xeon of these runs), else fp32
