# RePo (Zhu et al. 2023) (alda/agents/repo.py). Every agent value is the authors'
# release's (zchuning/repo, experiments/train_repo.py get_config; the README's DMC command
# sets no other). Where this differs from it:
# - the task preset's protocol (at the paper's scale: action repeat 4, or 2 on
#   finger-spin; 500,000 agent steps; evaluation every 10,000 steps on three suites, 10
#   episodes) instead of the release's action repeat 2 and one episode every 5,000 steps;
# - the filter restarts (belief, state and action zeroed) at every reset frame inside a
#   training sequence and takes the previous action from the data, so training and acting
#   run the same filter (the release zeroes only the state at a boundary, and acts from a
#   zero action at an episode's first frame);
# - the actor's entropy term uses the log-probabilities of the imagined actions (the
#   release averages 100 samples per state), and the mean action at evaluation is
#   tanh(mean) (the release takes the most likely of 100 samples);
# - the release's pixel decoder, a probe that trains nothing else, is left out.
# The encoder reads the newest frame of the stack; the belief is the memory. RePo samples
# agent.batch_size sequences: train.batch_size is not used.
train:
  seed_steps: 5000     # prefill 5000 random-action steps
agent:
  belief_size: 200     # belief_size
  state_size: 30       # state_size
  hidden_size: 200     # hidden_size
  batch_size: 50       # batch_size
  sequence_length: 50  # chunk_size
  horizon: 15          # horizon
  discount: 0.99       # gamma
  lam: 0.95            # gae_lambda
  model_lr: 0.0003     # model_lr
  actor_lr: 0.00008    # actor_lr
  value_lr: 0.00008    # value_lr
  beta_lr: 0.0001      # beta_lr
  init_beta: 0.00001   # init_beta
  target_kl: 3.0       # target_kl
  kl_balance: 0.8333333333333334  # repo.py: alpha = 5 / (1 + 5)
  grad_clip: 100.0     # grad_clip_norm
  action_entropy: 0.0003  # action_ent_coef
  train_every: 500     # train_every
  train_steps: 100     # train_steps
