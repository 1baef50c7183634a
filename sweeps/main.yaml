# The paper's main experiment (its main figure and the ALDA-QLAE ablation, 5 seeds
# each): ALDA, QLAE and the baselines DARLA, SAC+AE, RePo and SVEA on the 4 tasks = 120
# runs at the paper's scale, trained on `train`, evaluated zero-shot on color_hard and
# distracting_cs. For a GPU cluster; README.md, "Sweeps on a Ray cluster", gives the
# budget.
#   PLACES365_DIR=/data/places365 alda sweep sweeps/main.yaml --out runs/main --address auto
name: main
preset:  # each agent's paper-scale preset (its own hyperparameters, with their sources)
  alda:  # ALDA's per task (finger-spin turns the quantisation term on, as the release does)
    walker-walk: walker_walk
    cartpole-balance: cartpole_balance
    finger-spin: finger_spin
    ball_in_cup-catch: ball_in_cup_catch
  qlae: qlae_walker_walk
  darla:
    walker-walk: darla_walker_walk
    cartpole-balance: darla_cartpole_balance
    finger-spin: darla_finger_spin
    ball_in_cup-catch: darla_ball_in_cup_catch
  repo:
    walker-walk: repo_walker_walk
    cartpole-balance: repo_cartpole_balance
    finger-spin: repo_finger_spin
    ball_in_cup-catch: repo_ball_in_cup_catch
  sac_ae: sac_ae_walker_walk
  svea: svea_walker_walk
tasks: [walker-walk, cartpole-balance, finger-spin, ball_in_cup-catch]  # the paper's four
agents: [alda, qlae, darla, sac_ae, repo, svea]
seeds: [1, 2, 3, 4, 5]  # "Average of 5 seeds"
agent_settings:
  svea:
    agent.overlay_images: ${PLACES365_DIR}  # SVEA's overlay: the Places365 images
resources:
  cpus: 4     # rendering and the evaluation suites run on the CPU
  gpus: 0.5   # two runs share a GPU
max_retries: 3
