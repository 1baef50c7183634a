# Is the cartpole comparison's protocol tilted toward ALDA? Its batch 64 and 50-update
# seed burst were chosen on ALDA runs (sweeps/comparison_cartpole_cpu.yaml says so) and
# applied to every agent. This sweep reruns ALDA seed 1 and SVEA (conv) seed 1 on
# cartpole-balance with the sources' values instead, batch 128 and the 1,000-update
# burst, everything else the comparison's (action repeat 8, 16,000 agent steps, the same
# evaluations), to be read beside the committed seeds (docs/results/comparison_cartpole/).
#   alda sweep sweeps/cartpole_protocol_sensitivity.yaml --out runs/cartpole_protocol_sensitivity
#
# Cost, estimated before the start: batch 128 doubles the update's cost against the
# comparison's 64 (about 2 hours of one core a run there, on an AVX512-BF16 EPYC), and
# the burst adds 950 updates: about 4 core-hours a run, 8 for the two.
name: cartpole_protocol_sensitivity
preset:
  alda: cartpole_balance_cpu
  svea: svea_walker_walk
tasks: [cartpole-balance]
agents: [alda, svea]
seeds: [1]
settings:
  env.action_repeat: 8
  env.frame_stack: 3
  env.image_size: 64
  train.seed_steps: 1000
  train.seed_updates: 1000  # the sources' burst (the comparison: 50)
  train.batch_size: 128  # the paper's and every source's (the comparison: 64)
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
  train.analysis_frames: 0
  speed.precision: auto
  speed.compile: default
agent_settings:
  svea: {agent.augmentation: conv}
budget:
  steps: 16000
resources:
  cpus: 1
max_retries: 2
