# RePo's time scale, control 1 of 2 (issue 59): the RePo state control at the release's
# action repeat, 2, with the release's updates per simulator step (100 every 500 agent
# steps = every 1,000 simulator steps), over 128,000 simulator steps = 64,000 agent steps.
# Its pair, state_repo_control_ar8, differs only in the action repeat (8, the cartpole
# comparison's) and in what follows from it in agent steps, so the two runs see the same
# simulator steps, prefill, updates and evaluations:
#
#   | in simulator steps      | ar2 (this)              | ar8                    |
#   | budget                  | 128,000 (64,000 steps)  | 128,000 (16,000 steps) |
#   | random-action prefill   | 8,000 (4,000 steps)     | 8,000 (1,000 steps)    |
#   | 100 updates every       | 1,000 (500 steps)       | 1,000 (125 steps)      |
#   | evaluation every        | 16,000 (8,000 steps)    | 16,000 (2,000 steps)   |
#
# Every RePo value is agents/repo.yaml's (the release's), counted in agent steps as the
# release counts them: at action repeat 2 the 50-step training sequence spans 100
# simulator steps, the 15-step imagination 30, as the release tuned them; at 8, four
# times that. 12,000 updates each: about 4-5 core-hours a run where speed.precision=auto
# picks bf16 (RePo's whole update takes it: 1.25 s of CPU an update on a Zen 5 EPYC with
# AVX512-BF16, against 3.1 s in fp32), 13-16 in fp32 (3.9-4.8 s an update on a Zen 3
# core, the 2026-12-21 control).
#   MUJOCO_GL=egl alda train --config state_repo_control_ar2 --out runs/state_repo_ar2_s1
task_preset: cartpole_balance
agent_name: repo_state
env:
  action_repeat: 2
train:
  steps: 64000
  seed_steps: 4000
  buffer_capacity: 100000
  eval_every: 8000
  eval_episodes: 10
  checkpoint_every: 1000
  log_every: 1000
  seed: 1
  threads: 1
agent:
  train_every: 500
  train_steps: 100
speed:
  precision: auto  # bf16 where the CPU has it natively: RePo's whole update takes it
