# DARLA on finger-spin at the paper's scale: the task preset tasks/finger_spin.yaml with
# DARLA's keys (agents/darla.yaml, each with its source).
task_preset: finger_spin
agent_name: darla
