# SAC+ALDA on ball_in_cup-catch at the paper's scale (docs/method.md): the task preset
# tasks/ball_in_cup_catch.yaml with SAC+ALDA's keys (agents/alda.yaml).
task_preset: ball_in_cup_catch
agent_name: alda
