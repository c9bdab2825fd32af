# gpslab.algos.MPC: receding-horizon iLQR (a plan of `horizon` steps re-optimised at every
# control step). The defaults of every option come from gpslab.algos.mpc_settings.MPCSettings
# (registered as algo/mpc_settings; the inner iLQR's under `ilqr`, from ILQRSettings); this file
# only overrides, e.g. `algo.iterations_per_step=3 algo.ilqr.armijo=0`.
defaults:
  - mpc_settings
  - _self_
