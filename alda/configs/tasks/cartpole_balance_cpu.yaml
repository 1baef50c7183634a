# cartpole-balance on a 2-core CPU in 120 minutes of wall-clock (the cartpole_balance_cpu
# preset: docs/results/earlier_experiments.md, "The 120-minute preset, three seeds").
# The paper's protocol (paper.yaml) with only the run's settings sized for the CPU, each
# for a measured reason:
# - action_repeat 8 (paper: 4): one update per agent step, so a CPU-minute of updates
#   covers twice the simulated time of action repeat 4; an episode is 125 agent steps.
# - batch_size 64 (paper: 128): half the cost of an update at the paper's batch; at 32 the
#   earlier runs (action repeat 4) stayed near 500 in two hours.
# - seed_updates 50 (release: 1000): a long burst on the 1000 random-action steps alone
#   fitted the critic to random data; 50 is enough to start learning, measured 873 in 80
#   minutes at these settings against 501-507 with 500-1000.
# - eval_every 2000 on `train`, 10 episodes with the mean action (about 40 s); the shifted
#   suites (shifted_eval_every 30000) only at step 0 and at the last step. A round of all
#   three suites costs about two minutes in which nothing trains: every 2,000 steps that
#   was 12 of the 112 minutes, and the previous runs solved the task at 12,000 steps but
#   had not yet held it when the clock stopped (docs/results/earlier_experiments.md). The ~9 minutes
#   saved buy about 1,000 more updates.
# - time_limit_min 114: training stops at the first episode end past 114 minutes of
#   wall-clock (summed over resumes), then the last step is evaluated on every suite and
#   checkpointed; the previous runs took 2-3 minutes for that, so the run ends inside 120
#   minutes whatever the VM's speed; steps is only a ceiling.
# - precision auto and torch.compile: bf16 encoder/decoder where the CPU computes bf16
#   natively (AVX512-BF16 or AMX, as the Xeon these runs used: 1.73x the fp32 eager pace
#   with compile, docs/benchmarks.md), fp32 elsewhere (a CPU without them emulates bf16,
#   28x slower than fp32 on an AVX2 AMD EPYC); the log and meta.json say which it took.
base: paper
env:
  task: cartpole-balance
  action_repeat: 8
train:
  steps: 30000
  seed_updates: 50
  batch_size: 64
  buffer_capacity: 100000
  eval_every: 2000
  shifted_eval_every: 30000
  checkpoint_every: 2000
  log_every: 250
  seed: 1
  time_limit_min: 114
speed:
  precision: auto
  compile: default
