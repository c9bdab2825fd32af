# gpslab/Pendulum-track-state-v0 (thesis 3.5.2): reach upright (pi, 0) from (pi/2, 0).
id: gpslab/Pendulum-track-state-v0
kwargs:
  horizon: ${algo.horizon}   # the episode is the optimisation horizon
  max_torque: 10.0
  cost: intermediate         # intermediate | final_only | time_varying
  wp: 100.0                  # final angle-error weight
  wv: 10.0                   # final velocity weight
  wp_run: 10.0               # intermediate angle-error weight (x dt, x schedule)
  wv_run: 1.0                # intermediate velocity weight
  wc: 0.01                   # control weight (x dt)
  dt: 0.01
  m: 1.0
  l: 1.0
  b: 0.0
  g: 9.81
  integrator: semi_implicit  # semi_implicit | rk4
  start: [1.5707963267948966, 0.0]
  goal: [3.141592653589793, 0.0]
