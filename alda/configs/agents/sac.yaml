# Pixel SAC (the lower bound). Same SAC core and values as SAC+ALDA (docs/method.md: the
# authors' release), so the two differ only in the representation: ALDA's encoder and
# history encoder trained by the critic.
agent:
  num_latents: 12      # ALDA's encoder width (docs/method.md)
  embedding_size: 256  # ALDA's history-encoder width
  critic_lr: 0.001     # release: actor/critic Adam 1e-3
  encoder_tau: 0.05    # release
