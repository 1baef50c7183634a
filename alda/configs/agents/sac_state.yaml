# SAC on states (alda/agents/sac_state.py), a control of the pixel comparison: the SAC core
# with every value as the pixel agents take it (alda/agents/sac.py's, docs/method.md),
# over one Linear layer of the task's state vector. A state run sees no camera, so it
# evaluates on the train suite only, and it has no conv stack to compile.
env:
  observation: state
train:
  eval_suites: [train]
speed:
  compile: "off"
agent:
  embedding_size: 256  # the width of the one Linear layer (as ALDA's history encoder)
