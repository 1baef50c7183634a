# Section 4 and Figure "bio_ablation": SAC+QLAE against SAC+BioAE on walker-walk, which
# isolates what the associative step adds (BioAE has none). 5 seeds.
#   alda sweep sweeps/qlae_vs_bioae.yaml --out runs/qlae_vs_bioae --address auto
name: qlae_vs_bioae
preset:
  qlae: qlae_walker_walk
  bioae: bioae_walker_walk
tasks: [walker-walk]
agents: [qlae, bioae]
seeds: [1, 2, 3, 4, 5]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
