# DARLA on cartpole-balance at the paper's scale: the task preset tasks/cartpole_balance.yaml with
# DARLA's keys (agents/darla.yaml, each with its source).
task_preset: cartpole_balance
agent_name: darla
