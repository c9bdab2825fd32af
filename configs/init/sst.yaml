# iLQR starts from the open-loop plan of kinodynamic SST (thesis 3.5.3), on gpslab's numpy
# backend (OMPL's SST cannot be constructed from Python). Defaults and types:
# gpslab.algos.planners.SSTSettings (registered as init/sst_settings with `kind: sst`); this file
# overrides, e.g. `init=sst init.max_iterations=5000`. The defaults are 3.5.3's: SST spends all
# of max_iterations improving the plan's duration, and `horizon: null` lets it choose N.
defaults:
  - sst_settings
  - _self_
