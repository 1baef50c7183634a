# RePo on cartpole-balance at the paper's scale: the task preset tasks/cartpole_balance.yaml with
# RePo's keys (agents/repo.yaml, each with its source and where it differs from the release).
task_preset: cartpole_balance
agent_name: repo
