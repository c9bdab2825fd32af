# gpslab.algos.MPC: receding-horizon planning, a plan of `window` steps re-optimised at every
# control step of an episode of `horizon` steps, by the inner iLQR (`planner: ilqr`) or the
# derivative-free sampling planner (`planner: sampling`: predictive sampling, CEM, MPPI).
# Defaults and types: gpslab.algos.mpc_settings.MPCSettings (registered as algo/mpc_settings;
# the inner iLQR's under `ilqr`, typed by ILQRSettings; the sampling planner's under
# `sampling`, typed by SamplingSettings); this file overrides, e.g. `algo.window=60
# algo.ilqr.armijo=0` or `algo.planner=sampling algo.sampling.samples=32`.
defaults:
  - mpc_settings
  - _self_
