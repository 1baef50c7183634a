# cartpole-balance at the paper's scale: the comparison's protocol (paper.yaml).
base: paper
env:
  task: cartpole-balance
