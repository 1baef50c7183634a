# Appendix "Latent Study": ALDA on walker-walk with a larger latent space, 4 seeds. The
# paper does not list its sizes; 12 (the main result), 24 and 48 are this project's choice.
#   alda sweep sweeps/num_latents.yaml --out runs/num_latents --address auto
name: num_latents
preset: walker_walk
tasks: [walker-walk]
agents: [alda]
seeds: [1, 2, 3, 4]
grid:
  agent.num_latents: [12, 24, 48]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
