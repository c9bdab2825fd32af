# MPC recipe for SUPERball rolling (experiment=superball_mpc: off every face, 0.41-0.71 m/s):
# placed in `algo` or `algo.mpc`.
planner: sampling
window: 10              # 1 s at 10 Hz
iterations_per_step: 1
first_iterations: 2
sampling:
  samples: 16
  noise: 0.3
  knots: 4
  method: predictive
