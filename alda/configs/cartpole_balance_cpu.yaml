# ALDA solves cartpole-balance from pixels on a 2-core CPU in 120 minutes of wall-clock
# (docs/results/earlier_experiments.md, "The 120-minute preset, three seeds": seeds 1-3 ended at 904, 926 and 829, mean 886).
# Method, losses, optimisers and network as at the paper's scale (agents/alda.yaml,
# docs/method.md); only the run's settings are sized for the CPU, each for a measured
# reason: the task preset tasks/cartpole_balance_cpu.yaml says which and why.
# The earlier presets of this experiment are kept with their results in docs/results/.
task_preset: cartpole_balance_cpu
agent_name: alda
