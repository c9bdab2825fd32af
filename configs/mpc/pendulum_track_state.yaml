# MPC recipe for the thesis pendulum task (gpslab/Pendulum-track-state-v0, time-varying cost,
# 5 N m): upright from every start of experiment=pendulum_mdgps_modelfree's range at 4 ms per
# 10 ms step; placed in `algo.mpc` (init=mpc) or `algo`.
window: 60              # 0.6 s at 100 Hz, the task cost's own terminal term at the end
