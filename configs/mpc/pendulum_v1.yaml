# MPC recipe for Gymnasium's Pendulum-v1 (scripts/mpc_returns.py: -125 over 20 starts): placed
# in `algo` by an MPC experiment or in `algo.mpc` by an MDGPS one (init=mpc, teacher=mpc).
window: 30              # 1.5 s at 20 Hz
iterations_per_step: 3
terminal: lqr           # the LQR cost-to-go at upright closes the window
lqr_start: true         # and the LQR law's rollout competes as a start (no basin trap)
