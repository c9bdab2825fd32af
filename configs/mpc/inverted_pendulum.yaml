# MPC recipe for Gymnasium's InvertedPendulum-v5 through its registered adapter
# (scripts/mpc_returns.py): placed in `algo` or `algo.mpc`.
window: 25              # 1 s at 25 Hz
iterations_per_step: 2
