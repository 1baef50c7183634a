# DARLA on walker-walk at the paper's scale: the task preset tasks/walker_walk.yaml with
# DARLA's keys (agents/darla.yaml, each with its source).
task_preset: walker_walk
agent_name: darla
