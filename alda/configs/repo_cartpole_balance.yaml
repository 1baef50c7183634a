# RePo on cartpole-balance: repo_walker_walk's values (each with its source there); the task is the
# only change (action repeat follows it: 2 on finger-spin, 4 otherwise).
base: repo_walker_walk
env:
  task: cartpole-balance
