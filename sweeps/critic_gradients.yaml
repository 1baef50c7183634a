# Appendix: the critic's gradients into the encoder (ALDA CG) against ALDA, walker-walk,
# 4 seeds.
#   alda sweep sweeps/critic_gradients.yaml --out runs/critic_gradients --address auto
name: critic_gradients
preset:
  alda: walker_walk
  alda_cg: alda_cg_walker_walk
tasks: [walker-walk]
agents: [alda, alda_cg]
seeds: [1, 2, 3, 4]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
