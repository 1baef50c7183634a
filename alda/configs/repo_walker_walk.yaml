# RePo on walker-walk at the paper's scale: the task preset tasks/walker_walk.yaml with
# RePo's keys (agents/repo.yaml, each with its source and where it differs from the release).
task_preset: walker_walk
agent_name: repo
