# Appendix "Framestack Ablation": ALDA (frame stack folded into the batch, 1D-CNN history
# encoder) against ALDA (framestack) (the stack as input channels), walker-walk, 4 seeds.
#   alda sweep sweeps/framestack.yaml --out runs/framestack --address auto
name: framestack
preset:
  alda: walker_walk
  alda_framestack: alda_framestack_walker_walk
tasks: [walker-walk]
agents: [alda, alda_framestack]
seeds: [1, 2, 3, 4]
resources:
  cpus: 4
  gpus: 0.5
max_retries: 3
