# DARLA on ball_in_cup-catch: darla_walker_walk's values (each with its source there); the task is the
# only change (action repeat follows it: 2 on finger-spin, 4 otherwise).
base: darla_walker_walk
env:
  task: ball_in_cup-catch
