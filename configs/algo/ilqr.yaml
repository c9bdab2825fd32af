# gpslab.algos.ILQR: iLQR (or DDP with second_order: true), thesis chapter 3.
# The defaults of every option come from gpslab.algos.ilqr_settings.ILQRSettings (registered
# as algo/ilqr_settings); this file only overrides. Any option can be set on the command line,
# e.g. `algo.max_iter=50 algo.second_order=true`; a wrong key or value fails before any work.
defaults:
  - ilqr_settings
  - _self_

horizon: 137                 # N control steps; the env's episode length follows it
