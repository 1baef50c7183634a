# RePo on ball_in_cup-catch at the paper's scale: the task preset tasks/ball_in_cup_catch.yaml with
# RePo's keys (agents/repo.yaml, each with its source and where it differs from the release).
task_preset: ball_in_cup_catch
agent_name: repo
