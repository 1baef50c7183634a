# SAC+ALDA's method keys (docs/method.md, "Hyperparameters"); its other keys are the
# dataclass defaults, the authors' release's (alda/agents/sac_alda.py and its bases).
agent:
  beta: 100.0               # the association's inverse temperature (paper)
  num_latents: 12           # latents per frame (paper)
  values_per_latent: 12     # codebook values per latent (paper)
  quantization_weight: 0.0  # release: no quantisation term, the codebook stays fixed
tasks:  # what the release sets for one task only, by task preset
  finger_spin:
    agent:
      quantization_weight: 0.01  # the release's finger-spin config turns the quantisation term on
