# Appendix "SVEA (color easy)": SVEA with its Places365 overlay against SVEA that sees
# color_easy instead, walker-walk, 5 seeds; ALDA's walker-walk runs of sweeps/main.yaml
# are the third curve (alda report runs/main runs/svea_color_easy --by env.train_suite).
# The paper uses color_easy as SVEA's augmentation; here SVEA (color easy) collects its
# training episodes in color_easy (env.train_suite), with its overlay augmentation as
# usual: the nearest this harness has; say so when reporting.
#   PLACES365_DIR=/data/places365 alda sweep sweeps/svea_color_easy.yaml --out runs/svea_ce
name: svea_color_easy
preset: svea_walker_walk
tasks: [walker-walk]
agents: [svea]
seeds: [1, 2, 3, 4, 5]
grid:
  env.train_suite: [train, color_easy]
agent_settings:
  svea:
    agent.overlay_images: ${PLACES365_DIR}
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
