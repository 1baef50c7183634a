# The ball_in_cup-catch comparison's protocol at 100k simulator steps (the task preset
# tasks/ball_in_cup_catch_cpu.yaml says where each run setting comes from), with ALDA's
# method keys (agents/alda.yaml). sweeps/comparison_ball_in_cup_cpu.yaml runs this
# protocol for every agent.
task_preset: ball_in_cup_catch_cpu
agent_name: alda
