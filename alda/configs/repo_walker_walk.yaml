# RePo (Zhu et al. 2023) on walker-walk at the paper's scale (alda/agents/repo.py). Every
# agent value is the authors' release's (zchuning/repo, experiments/train_repo.py
# get_config; the README's DMC command sets no other). Where this differs from it:
# - the comparison's protocol below (action repeat 4, or 2 on finger-spin; 500,000 agent
#   steps; evaluation every 10,000 steps on three suites, 10 episodes) instead of the
#   release's action repeat 2 and one episode every 5,000 steps;
# - the filter restarts (belief, state and action zeroed) at every reset frame inside a
#   training sequence and takes the previous action from the data, so training and acting
#   run the same filter (the release zeroes only the state at a boundary, and acts from a
#   zero action at an episode's first frame);
# - the actor's entropy term uses the log-probabilities of the imagined actions (the
#   release averages 100 samples per state), and the mean action at evaluation is
#   tanh(mean) (the release takes the most likely of 100 samples);
# - the release's pixel decoder, a probe that trains nothing else, is left out.
agent_name: repo
env:
  task: walker-walk
  action_repeat: null  # paper default: 2 for finger-spin, 4 otherwise
  frame_stack: 3       # the encoder reads the newest frame; the belief is the memory
  image_size: 64
train:  # the comparison's protocol for every agent (docs/method.md, "Training protocol")
  steps: 500000
  seed_steps: 5000     # prefill 5000 random-action steps
  batch_size: 128      # unused: RePo samples agent.batch_size sequences
  buffer_capacity: 1000000
  eval_every: 10000
  eval_episodes: 10
  eval_suites: [train, color_hard, distracting_cs]
  checkpoint_every: 50000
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
