# Appendix "SVEA (color easy)": SVEA trained directly in color_easy as its (weaker) data
# augmentation, instead of the Places365 overlay: agent.augmentation=none (the random
# shift only, no augmented view) with env.train_suite=color_easy, walker-walk, 5 seeds.
# The other two curves of the figure come from sweeps/main.yaml's walker-walk runs: SVEA
# with its overlay, and ALDA:
#   alda sweep sweeps/svea_color_easy.yaml --out runs/svea_ce
#   alda report runs/main runs/svea_ce --by env.train_suite
name: svea_color_easy
preset: svea_walker_walk
tasks: [walker-walk]
agents: [svea]
seeds: [1, 2, 3, 4, 5]
settings:
  env.train_suite: color_easy
  agent.augmentation: none
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
