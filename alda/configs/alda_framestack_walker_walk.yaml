# ALDA (framestack), the appendix's ablation, on walker-walk: the task preset
# tasks/walker_walk.yaml with the agent's keys (agents/alda_framestack.yaml).
task_preset: walker_walk
agent_name: alda_framestack
