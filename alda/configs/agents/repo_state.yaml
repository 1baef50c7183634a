# RePo on states (alda/agents/repo_state.py), a control of the pixel comparison's RePo:
# every agent value is agents/repo.yaml's (the release's; RePoConfig's defaults), the
# frame encoder replaced by the release's SymbolicEncoder over the task's state vector.
# A state run sees no camera, so it evaluates on the train suite only, and it has no
# conv stack to compile.
env:
  observation: state
train:
  seed_steps: 5000     # prefill 5000 random-action steps (agents/repo.yaml)
  eval_suites: [train]
speed:
  compile: "off"
