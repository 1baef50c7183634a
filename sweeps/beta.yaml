# Appendix "Beta Study": ALDA on walker-walk with beta = 1, 10, 50 against the main
# result's 100, 4 seeds ("Average of 4 seeds").
#   alda sweep sweeps/beta.yaml --out runs/beta --address auto
name: beta
preset: walker_walk
tasks: [walker-walk]
agents: [alda]
seeds: [1, 2, 3, 4]
grid:
  agent.beta: [1, 10, 50, 100]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
