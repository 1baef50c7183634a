# SAC+BioAE on walker-walk (the paper's QLAE-vs-BioAE ablation): the task preset
# tasks/walker_walk.yaml with BioAE's keys (agents/bioae.yaml).
task_preset: walker_walk
agent_name: bioae
