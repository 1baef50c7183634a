# ball_in_cup-catch at the paper's scale: the comparison's protocol (paper.yaml).
base: paper
env:
  task: ball_in_cup-catch
