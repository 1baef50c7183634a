# SAC+QLAE on walker-walk (the paper's ALDA-vs-QLAE ablation). SAC and the network as
# SAC+ALDA (docs/method.md); the latent model is QLAE's argmin quantisation. Loss weights:
# the ALDA authors' QLAE settings (SumeetBatra/disentanglement_playground,
# disentangle/configs/qlae.yaml).
agent_name: qlae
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
  values_per_latent: 12
  quantization_weight: 0.01   # qlae.yaml lambdas.quantization
  commitment_weight: 0.01     # qlae.yaml lambdas.commitment
  encoder_weight_decay: 0.1   # qlae.yaml weight_decay
  encoder_lr: 0.001           # qlae.yaml model_lr
  latent_lr: 0.001            # qlae.yaml latent_lr
