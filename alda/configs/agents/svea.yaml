# SVEA (Hansen et al. 2021). Every agent value: the DMControl Generalization Benchmark's
# src/arguments.py (svea); frames 64x64 as for every agent here (the benchmark uses
# 84x84). The overlay needs a folder of images: give agent.overlay_images=PATH/TO/places365
# (the paper's), or agent.augmentation=conv.
agent:
  augmentation: overlay   # the ALDA paper's SVEA row: random overlay with Places365
  num_shared_layers: 11   # --num_shared_layers 11
  num_filters: 32         # --num_filters 32
  embedding_size: 100     # --projection_dim 100
  hidden_dim: 1024        # --hidden_dim 1024
  svea_alpha: 0.5         # --svea_alpha 0.5
  svea_beta: 0.5          # --svea_beta 0.5
  shift_pad: 4            # sample_drq: random shift of 4 pixels
  actor_update_freq: 2    # --actor_update_freq 2
  target_update_freq: 2   # --critic_target_update_freq 2
  critic_tau: 0.01        # --critic_tau 0.01
  encoder_tau: 0.05       # --encoder_tau 0.05
  init_temperature: 0.1   # --init_temperature 0.1
  alpha_lr: 0.0001        # --alpha_lr 1e-4
  alpha_beta1: 0.5        # --alpha_beta 0.5
