# SAC+QLAE (the paper's ALDA-vs-QLAE ablation). SAC and the network as SAC+ALDA
# (docs/method.md); the latent model is QLAE's argmin quantisation. Loss weights: the ALDA
# authors' QLAE settings (SumeetBatra/disentanglement_playground,
# disentangle/configs/qlae.yaml).
agent:
  num_latents: 12
  values_per_latent: 12
  quantization_weight: 0.01   # qlae.yaml lambdas.quantization
  commitment_weight: 0.01     # qlae.yaml lambdas.commitment
  encoder_weight_decay: 0.1   # qlae.yaml weight_decay
  encoder_lr: 0.001           # qlae.yaml model_lr
  latent_lr: 0.001            # qlae.yaml latent_lr
