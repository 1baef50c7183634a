# The ball_in_cup-catch comparison's protocol at 100k simulator steps (issue: the
# comparison on a task where doing nothing scores little). Every run setting is the
# paper's or its sources', chosen on no agent's runs:
# - action_repeat 4: the paper's for every task but finger-spin; 25,000 agent steps are
#   100,000 simulator steps, the budget of the published 100k tables (CURL, DrQ, SVEA).
# - batch_size 128 and a 1,000-update burst after the 1,000 random-action steps (the
#   release's and SAC+AE's, pytorch_sac_ae train.py: init_steps updates at step
#   init_steps), then one update per agent step.
# - replay of 100,000 transitions: the whole run is kept.
# - evaluation with the mean action, 10 episodes: `train` every 2,500 steps, color_hard
#   and distracting_cs every 5,000, the other shifted suites at 0 and 25,000.
# - no time limit: every agent runs the same number of environment steps.
# - precision auto and torch.compile: the same rule for every agent's conv stacks (bf16
#   where the CPU has native bf16, fp32 elsewhere); meta.json records the choice.
# sweeps/comparison_ball_in_cup_cpu.yaml runs this protocol for every agent.
base: paper
env:
  task: ball_in_cup-catch
  action_repeat: 4
train:
  steps: 25000
  seed_updates: 1000
  buffer_capacity: 100000
  eval_every: 2500
  eval_suites: [train, color_hard, distracting_cs, color_easy, video_easy, video_hard]
  shifted_eval_every: 5000
  suite_eval_every: {color_easy: 25000, video_easy: 25000, video_hard: 25000}
  checkpoint_every: 2500
  log_every: 250
  seed: 1
  time_limit_min: 0
speed:
  precision: auto
  compile: default
