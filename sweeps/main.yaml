# The paper's main experiment (Figure 3 and Table 1): 4 tasks x 6 agents x 5 seeds =
# 120 runs at the paper's scale, trained on `train`, evaluated zero-shot on color_hard and
# distracting_cs. For a GPU cluster; README.md, "Sweeps on a Ray cluster", gives the budget.
# DARLA and RePo, the paper's two other baselines, are not agents here yet (issue 16).
#   PLACES365_DIR=/data/places365 alda sweep sweeps/main.yaml --out runs/main --address auto
name: main
preset:  # each agent's paper-scale preset (its own hyperparameters, with their sources)
  alda:  # ALDA's per task (finger-spin turns the quantisation term on, as the release does)
    walker-walk: walker_walk
    cartpole-balance: cartpole_balance
    finger-spin: finger_spin
    ball_in_cup-catch: ball_in_cup_catch
  sac: sac_walker_walk
  sac_ae: sac_ae_walker_walk
  svea: svea_walker_walk
  qlae: qlae_walker_walk
  bioae: bioae_walker_walk
tasks: [walker-walk, cartpole-balance, finger-spin, ball_in_cup-catch]  # the paper's four
agents: [alda, sac, sac_ae, svea, qlae, bioae]
seeds: [1, 2, 3, 4, 5]  # "Average of 5 seeds"
agent_settings:
  svea:
    agent.overlay_images: ${PLACES365_DIR}  # SVEA's overlay: the Places365 images
resources:
  cpus: 4     # rendering and the evaluation suites run on the CPU
  gpus: 0.5   # two runs share a GPU
max_retries: 3
