# SAC+ALDA on walker-walk at the paper's scale (docs/method.md): the task preset
# tasks/walker_walk.yaml with SAC+ALDA's keys (agents/alda.yaml).
task_preset: walker_walk
agent_name: alda
