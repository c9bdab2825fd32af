# gpslab.algos.MDGPS: Mirror Descent Guided Policy Search, thesis chapter 4. Defaults and types:
# gpslab.algos.mdgps.settings.MDGPSSettings (registered as algo/mdgps_settings); this file
# overrides. The experiment sets the conditions and the held-out evaluation.
defaults:
  - mdgps_settings
  - _self_

horizon: 180                 # T steps per sample (1.8 s at 100 Hz); the env follows it
