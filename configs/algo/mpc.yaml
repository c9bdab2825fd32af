# gpslab.algos.MPC: receding-horizon iLQR, a plan of `window` steps re-optimised at every control
# step of an episode of `horizon` steps. Defaults and types: gpslab.algos.mpc_settings.MPCSettings
# (registered as algo/mpc_settings; the inner iLQR's under `ilqr`, typed by ILQRSettings); this
# file overrides, e.g. `algo.window=60 algo.ilqr.armijo=0`.
defaults:
  - mpc_settings
  - _self_
