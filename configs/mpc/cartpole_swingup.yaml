# MPC recipe for dm_control cartpole/swingup with the cost terms of env/dm_cartpole.yaml
# (experiment=cartpole_swingup: 823 over 10 held-out starts, real time): placed in `algo` or
# `algo.mpc`.
planner: sampling
window: 90              # 0.9 s (100 was 11 ms per 10 ms step here; 90: 8.7 ms, the same returns)
iterations_per_step: 1
first_iterations: 3
sampling:
  method: mppi          # the weighted average: a steadier hold than the best sample alone
  samples: 6
  noise: 0.3
  knots: 3
