# RePo on finger-spin at the paper's scale: the task preset tasks/finger_spin.yaml with
# RePo's keys (agents/repo.yaml, each with its source and where it differs from the release).
task_preset: finger_spin
agent_name: repo
