# DARLA (Higgins et al. 2017): stage 1 trains a beta-VAE on frames collected with random
# actions, stage 2 SAC on its frozen posterior means (alda/agents/darla.py). SAC values as
# SAC+ALDA's (docs/method.md), so the two differ in the representation only.
# Reconstruction: DARLA's own beta-VAE_DAE (reconstruction: dae): a denoising autoencoder
# is trained first on the same frames, then the beta-VAE's reconstruction is the squared
# L2 distance between the DAE's codes of the frame and of its reconstruction
# (alda/agents/darla_dae.py). `reconstruction: pixel` is the Bernoulli pixel loss every
# DARLA run before it used (and what a config without the key means).
train:
  # Stage 1's data: DARLA's random-action exploration. 50,000 frames (10% of the paper
  # protocol's 500,000 steps, every one counted in its budget) is this project's choice:
  # the paper gives none. On a shorter protocol, a tenth of its steps (the comparison
  # sweeps set it).
  seed_steps: 50000
agent:
  reconstruction: dae   # DARLA's beta-VAE_DAE (Higgins et al. 2017, section 2.2)
  dae_bottleneck: 100   # the DAE's code, J (this project's value, not checked against DARLA's appendix)
  dae_mask: 0.5         # masking noise: half the pixels set to 0 (this project's choice)
  dae_lr: 0.001         # this project's probe (scripts/darla_stage1_probe.py): at 1e-4 the DAE kept to the mean frame
  dae_updates: null     # as many as the beta-VAE's, at least 4,800 (this project's probe)
  latent_dim: 32        # DARLA's beta-VAE latents (Higgins et al. 2017)
  beta: 4.0             # this project's choice for a pixel loss; beta-VAE paper's range
  vae_hidden: 256       # beta-VAE paper's image network
  vae_lr: 0.0001        # beta-VAE paper: Adam 1e-4
  vae_batch_size: 64    # beta-VAE paper: batch 64
  vae_updates: null     # stage 1 follows the seed phase: 64 passes over its frames (at 50,000 frames, 50,000 updates of 64)
  vae_checkpoint_every: 5000
  embedding_size: 256   # ALDA's history-encoder width: the heads' input as ALDA's
  critic_lr: 0.001      # release: actor/critic Adam 1e-3
  encoder_tau: 0.05     # release
