# A laptop-sized sweep: 2 agents x 2 seeds on cartpole-balance, seconds per run. It runs
# the same code path as the paper-scale sweeps (tests/test_sweep.py kills and re-runs it).
#   alda sweep sweeps/smoke.yaml --out runs/smoke
name: smoke
preset: cpu
tasks: [cartpole-balance]
agents: [alda, sac]
seeds: [1, 2]
settings:
  env.action_repeat: 25      # 40 agent steps per episode
  env.image_size: 32
  train.seed_steps: 20
  train.seed_updates: 4
  train.batch_size: 8
  train.checkpoint_every: 40
  train.eval_every: 40
  train.eval_episodes: 1
  train.eval_suites: [train]
  train.log_every: 20
  train.analysis_frames: 0
  agent.hidden_dim: 32
  agent.embedding_size: 32
budget:
  steps: 120
resources:
  cpus: 1
max_retries: 2
