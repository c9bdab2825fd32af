# gpslab/Pendulum-energy-v0 (thesis 3.5.4): reach the energy of the upright state.
id: gpslab/Pendulum-energy-v0
kwargs:
  horizon: ${algo.horizon}
  max_torque: 10.0
  we: 1.0
  we_final: 10.0
  wc: 0.01
  energy_hessian: gauss_newton   # gauss_newton (PSD, default) | exact
  dt: 0.01
  start: [1.5707963267948966, 0.0]
  goal: [3.141592653589793, 0.0]
