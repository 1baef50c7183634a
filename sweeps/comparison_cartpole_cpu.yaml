# The paper's comparison measured on a 2-core CPU: ALDA against SAC+AE, SVEA (conv),
# DARLA and RePo (the paper's main figure), then pixel SAC (the lower bound) and QLAE (the
# ablation), on cartpole-balance, seeds 1-3: 21 runs, about two hours of one core each,
# one run per core (results: docs/results/comparison_cartpole/).
#   alda sweep sweeps/comparison_cartpole_cpu.yaml --out runs/comparison_cartpole
# Re-running the same command resumes the unfinished runs and skips the finished ones.
#
# One protocol for every agent: the run settings of the `cartpole_balance_cpu` preset that
# are not the method's (action repeat 8, frame stack 3, 64x64, replay capacity 100,000,
# 1,000 random-action steps, batch 64, the 50-update burst where the agent has one), and
# 16,000 agent steps for every agent (equal environment steps, no time limit). Evaluation
# with the mean action, 10 episodes: `train` every 2,000 steps; color_hard and
# distracting_cs every 4,000; color_easy, video_easy and video_hard at 0 and 16,000.
# Each agent's method hyperparameters come from its own preset (their sources are there).
#
# Every agent computes its conv stacks by one rule, the `speed` section: precision auto
# (bf16 where the CPU has native bf16 instructions, else fp32) and torch.compile (same
# mathematics, tested per agent; meta.json records the precision each run took).
#
# Per agent:
# - svea: agent.augmentation=conv (random convolution): no image set is available here
#   that is not drawn from the evaluation suites, so these runs are "SVEA (conv)", not
#   the paper's Places365 overlay. Random conv is SVEA's other published variant and the
#   one the benchmark's release calls in its SVEA critic update (src/algorithms/svea.py).
# - darla: stage 1's random-action frames are part of the 16,000 steps, a tenth of them
#   (1,600) as at paper scale (50,000 of 500,000); its beta-VAE takes 64 passes over
#   them (agent.vae_updates null: 1,600 updates of 64 frames), the paper-scale preset's
#   ratio. The committed DARLA runs reconstruct pixels (`darla (pixel target)`: they
#   predate the DAE target, which the preset now sets); DARLA with its own stage 1 at a
#   probed size is sweeps/comparison_cartpole_darla_dae.yaml.
# - repo: its own batch (50 sequences of 50) and schedule (100 updates every 500 steps);
#   1,000 prefill steps instead of the release's 5,000, as every agent here.
name: comparison_cartpole_cpu
preset:
  alda: cartpole_balance_cpu
  sac_ae: sac_ae_walker_walk
  svea: svea_walker_walk
  darla: darla_cartpole_balance
  repo: repo_cartpole_balance
  sac: sac_walker_walk
  qlae: qlae_walker_walk
tasks: [cartpole-balance]
agents: [alda, sac_ae, svea, darla, repo, sac, qlae]
seeds: [1, 2, 3]
settings:
  env.action_repeat: 8
  env.frame_stack: 3
  env.image_size: 64
  train.seed_steps: 1000
  train.seed_updates: 50
  train.batch_size: 64
  train.buffer_capacity: 100000
  train.eval_every: 2000
  train.eval_episodes: 10
  train.eval_suites: [train, color_hard, distracting_cs, color_easy, video_easy, video_hard]
  train.shifted_eval_every: 4000
  train.suite_eval_every: {color_easy: 16000, video_easy: 16000, video_hard: 16000}
  train.checkpoint_every: 2000
  train.keep_checkpoints: 2
  train.log_every: 250
  train.time_limit_min: 0
  train.analysis_frames: 0  # alda analyze runs on the final checkpoints afterwards
  speed.precision: auto
  speed.compile: default
agent_settings:
  svea: {agent.augmentation: conv}
  darla: {train.seed_steps: 1600}
budget:
  steps: 16000
resources:
  cpus: 1
max_retries: 2
