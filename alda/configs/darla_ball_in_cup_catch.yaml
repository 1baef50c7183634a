# DARLA on ball_in_cup-catch at the paper's scale: the task preset tasks/ball_in_cup_catch.yaml with
# DARLA's keys (agents/darla.yaml, each with its source).
task_preset: ball_in_cup_catch
agent_name: darla
