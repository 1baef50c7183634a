# SAC+QLAE on walker-walk (the paper's ALDA-vs-QLAE ablation): the task preset
# tasks/walker_walk.yaml with QLAE's keys (agents/qlae.yaml).
task_preset: walker_walk
agent_name: qlae
