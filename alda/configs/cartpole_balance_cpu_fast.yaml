# The first cartpole-balance experiment (docs/results/cartpole_balance/config.yaml) rerun
# on the fast path: identical method, task, batch (32), action repeat (4), seed phase and
# evaluation schedule; only speed switches differ, so the curve is comparable step for step.
# - speed.precision bf16: the encoder/decoder stacks run in bfloat16 (autocast, GroupNorm
#   kept in bf16); critic, actor and the losses stay fp32. With the fused Adam steps (on
#   for every run) an update at batch 32 costs ~0.2 s instead of ~0.3 s in fp32.
# - train.eval_workers 2: during an evaluation round training waits, so both cores run
#   episodes (each suite split in two chunks; the returns equal in-process evaluation).
# - 20,000 agent steps (80,000 simulator steps): what fits in about 110 minutes here.
agent_name: alda
env:
  task: cartpole-balance
  action_repeat: 4
train:
  steps: 20000
  seed_steps: 1000
  seed_updates: 500
  batch_size: 32
  buffer_capacity: 100000
  eval_every: 2500
  eval_episodes: 10
  eval_workers: 2
  checkpoint_every: 2500
  log_every: 250
  seed: 1
speed:
  precision: auto  # bf16 where the CPU has it natively (as the Xeon of these runs), else fp32
