# Pixel SAC (the lower bound) on walker-walk at the paper's scale: the task preset
# tasks/walker_walk.yaml with its keys (agents/sac.yaml).
task_preset: walker_walk
agent_name: sac
