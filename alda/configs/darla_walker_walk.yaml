# DARLA (Higgins et al. 2017) on walker-walk at the paper's scale: stage 1 trains a
# beta-VAE on frames collected with random actions, stage 2 SAC on its frozen posterior
# means (alda/agents/darla.py). SAC values as SAC+ALDA's (docs/method.md), so the two
# differ in the representation only.
# Reconstruction: pixels with a Bernoulli likelihood, not DARLA's denoising-autoencoder
# features: that target needs a third network and training stage, and DMControl's clean
# renders of a few bodies on a plain floor are the case where pixel reconstruction
# already carries the factors (the beta-VAE paper's own setting). Say so when reporting.
agent_name: darla
env:
  task: walker-walk
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3
  image_size: 64  # the paper's frame size for every agent of the comparison
train:  # the comparison's protocol for every agent (docs/method.md, "Training protocol")
  steps: 500000
  # Stage 1's data: DARLA's random-action exploration. 50,000 frames (10% of the run's
  # steps, every one counted in its budget) is this project's choice: the paper gives none.
  seed_steps: 50000
  batch_size: 128
  buffer_capacity: 1000000
  eval_every: 10000
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 50000
agent:
  latent_dim: 32        # DARLA's beta-VAE latents (Higgins et al. 2017)
  beta: 4.0             # this project's choice for a pixel loss; beta-VAE paper's range
  vae_hidden: 256       # beta-VAE paper's image network
  vae_lr: 0.0001        # beta-VAE paper: Adam 1e-4
  vae_batch_size: 64    # beta-VAE paper: batch 64
  vae_updates: null     # stage 1 follows the seed phase: 64 passes over its frames (here 50,000 updates of 64)
  vae_checkpoint_every: 5000
  embedding_size: 256   # ALDA's history-encoder width: the heads' input as ALDA's
  critic_lr: 0.001      # release: actor/critic Adam 1e-3
  encoder_tau: 0.05     # release
