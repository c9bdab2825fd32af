# gpslab.algos.MDGPS: Mirror Descent Guided Policy Search, thesis chapter 4.
# The defaults of every option come from gpslab.algos.mdgps.settings.MDGPSSettings (registered
# as algo/mdgps_settings); this file only overrides. Conditions and the held-out evaluation are
# set by the experiment (top-level `conditions`, `evaluation`).
defaults:
  - mdgps_settings
  - _self_

horizon: 180                 # T steps per sample; the env's episode length follows it
