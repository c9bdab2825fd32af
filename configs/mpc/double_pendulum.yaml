# MPC recipe for InvertedDoublePendulum-v5 with the cost terms of env/double_pendulum.yaml:
# placed in `algo` or `algo.mpc`.
window: 20              # 1 s at 20 Hz
iterations_per_step: 2
