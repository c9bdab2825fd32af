# gpslab/Pendulum-custom-behavior-v0 (thesis 3.5.5): swing within |theta| <= pi/4 at |thd| ~ 1.
id: gpslab/Pendulum-custom-behavior-v0
kwargs:
  horizon: ${algo.horizon}
  max_torque: 10.0
  theta_band: 0.7853981633974483
  speed: 1.0
  wp: 1000.0
  wv: 10.0
  wc: 0.01
  dt: 0.01
  start: [1.5707963267948966, 0.0]
