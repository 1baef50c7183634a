# DARLA's stage 1 on cartpole-balance, checked on its own terms (issue 24: DARLA did not
# learn cartpole-balance in the comparison, and its beta-VAE had nearly collapsed, KL
# 0.0077-0.0097 nats). Stage 1 only: the comparison's 1,600 random-action frames
# (sweeps/comparison_cartpole_cpu.yaml's settings), its beta-VAE trained with beta 4 or 1
# for 1,600 (the comparison's) or 6,400 updates, then `alda analyze` of the encoder on
# 1,000 training-suite frames. A setting is chosen on stage 1's own KL and reconstruction
# (pretrain.csv) and the linear probe of the posterior means against the simulator's
# state (analysis/state_probe.csv), never on an evaluation suite; only `train` is
# evaluated here (10 episodes at step 1,601, a nearly untrained policy).
#   alda sweep sweeps/darla_stage1_cartpole.yaml --out runs/darla_stage1
name: darla_stage1_cartpole
preset: darla_cartpole_balance
tasks: [cartpole-balance]
agents: [darla]
seeds: [1]
grid:
  agent.beta: [4.0, 1.0]
  agent.vae_updates: [1600, 6400]
settings:
  env.action_repeat: 8
  env.frame_stack: 3
  env.image_size: 64
  train.seed_steps: 1600
  train.seed_updates: 50
  train.batch_size: 64
  train.buffer_capacity: 100000
  train.eval_every: 100000
  train.eval_episodes: 10
  train.eval_suites: [train]
  train.checkpoint_every: 2000
  train.log_every: 250
  train.time_limit_min: 0
  train.analysis_frames: 1000
  speed.precision: auto
  speed.compile: default
budget:
  steps: 1601
resources:
  cpus: 1
max_retries: 1
