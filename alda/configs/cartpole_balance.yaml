# SAC+ALDA on cartpole-balance at the paper's scale (docs/method.md): the task preset
# tasks/cartpole_balance.yaml with SAC+ALDA's keys (agents/alda.yaml).
task_preset: cartpole_balance
agent_name: alda
