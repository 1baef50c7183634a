# SAC+BioAE (the paper's QLAE-vs-BioAE ablation). SAC and the network as SAC+ALDA
# (docs/method.md); the latents are BioAE's. Weights: the ALDA authors' BioAE settings
# (SumeetBatra/disentanglement_playground, disentangle/configs/bio_ae.yaml and
# disentangle/autoencoder/bio_ae.py).
agent:
  num_latents: 12
  reconstruction_weight: 1.0   # bio_ae.yaml lambdas.recon (BCE summed over pixels)
  activity_weight: 1.0         # bio_ae.yaml lambdas.ent: 0.5 |z|^2
  weight_energy_weight: 0.03   # bio_ae.yaml lambdas.weight (decoder non-conv weights)
  encoder_lr: 0.001            # bio_ae.yaml lr
  encoder_weight_decay: 0.0    # bio_ae.py: the energies regularise, no weight decay
