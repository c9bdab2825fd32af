# MPC recipe for dm_control pendulum/swingup (scripts/mpc_returns.py: 857): placed in `algo`
# or `algo.mpc`.
window: 60              # 1.2 s at 50 Hz
iterations_per_step: 2
