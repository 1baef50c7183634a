# SAC+BioAE on walker-walk (the paper's QLAE-vs-BioAE ablation). SAC and the network as
# SAC+ALDA (docs/method.md); the latents are BioAE's. Weights: the ALDA authors' BioAE
# settings (SumeetBatra/disentanglement_playground, disentangle/configs/bio_ae.yaml and
# disentangle/autoencoder/bio_ae.py).
agent_name: bioae
env:
  task: walker-walk
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3
  image_size: 64  # the paper's frame size for every agent of the comparison
train:  # the comparison's protocol for every agent (docs/method.md, "Training protocol")
  steps: 500000
  seed_steps: 1000
  batch_size: 128
  buffer_capacity: 1000000
  eval_every: 10000
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 50000
agent:
  num_latents: 12
  reconstruction_weight: 1.0   # bio_ae.yaml lambdas.recon (BCE summed over pixels)
  activity_weight: 1.0         # bio_ae.yaml lambdas.ent: 0.5 |z|^2
  weight_energy_weight: 0.03   # bio_ae.yaml lambdas.weight (decoder non-conv weights)
  encoder_lr: 0.001            # bio_ae.yaml lr
  encoder_weight_decay: 0.0    # bio_ae.py: the energies regularise, no weight decay
