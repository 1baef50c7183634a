# Appendix "Latent Study": ALDA on walker-walk with a larger latent space, 4 seeds. The
# study's latent counts: 12 (the main result), 20, 32 and 64.
#   alda sweep sweeps/num_latents.yaml --out runs/num_latents --address auto
name: num_latents
preset: walker_walk
tasks: [walker-walk]
agents: [alda]
seeds: [1, 2, 3, 4]
grid:
  agent.num_latents: [12, 20, 32, 64]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
