# SAC+AE on walker-walk: the task preset tasks/walker_walk.yaml with SAC+AE's keys
# (agents/sac_ae.yaml, each with its source).
task_preset: walker_walk
agent_name: sac_ae
