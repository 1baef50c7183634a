# SAC+ALDA on finger-spin at the paper's scale (docs/method.md): the task preset
# tasks/finger_spin.yaml with SAC+ALDA's keys (agents/alda.yaml, whose finger_spin lines
# turn the quantisation term on, as the release's finger-spin config does).
task_preset: finger_spin
agent_name: alda
