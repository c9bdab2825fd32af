"""LQR demo (thesis chapter 2): stabilise the upright pendulum with the tracking LQR of 2.2.4.

Usage::

    python -m gpslab.scripts.lqr_demo [--out DIR] [--offset 0.3]

Prints the upright gains (discrete, from finite differences of the simulator, and the
continuous CARE gain of the linearised model), simulates the closed loop from ``offset`` rad
off upright with the thesis pendulum (m = l = 1, b = 0, g = 9.81, dt = 0.01, semi-implicit
Euler) and writes a phase plot ``lqr_upright.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium
import numpy as np

import gpslab  # noqa: F401
from gpslab.algos.lqr import continuous_infinite_lqr, track_state_lqr


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/lqr_demo"))
    parser.add_argument("--offset", type=float, default=0.3, help="initial angle offset (rad)")
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args(argv)
    env = gymnasium.make("gpslab/Pendulum-track-state-v0").unwrapped
    dt, g = env.dt, env.physics.g
    # Q dt, R dt: the discrete problem approximating the continuous cost with Q = I, R = 1
    policy = track_state_lqr(env, x_star=[np.pi, 0.0], u_star=[0.0], Q=np.eye(2) * dt,
                             R=np.eye(1) * dt)
    K_c = continuous_infinite_lqr(np.array([[0.0, 1.0], [g, 0.0]]), np.array([[0.0], [1.0]]),
                                  np.eye(2), np.eye(1)).K
    print(f"discrete gain (finite differences, semi-implicit Euler, dt = {dt}): {policy.K.ravel()}")
    print(f"continuous gain (CARE, Q = I, R = 1):                       {K_c.ravel()}")
    x = np.array([np.pi - args.offset, 0.0])
    xs = [x]
    for _ in range(round(args.seconds / dt)):
        x = env.step_state(x, policy(x))
        xs.append(x)
    xs = np.array(xs)
    err = np.abs(env.state_difference(xs[-1], np.array([np.pi, 0.0])))
    print(f"after {args.seconds:g} s from {args.offset} rad off upright: |e_theta| = {err[0]:.2e} rad, "
          f"|e_thd| = {err[1]:.2e} rad/s, max |u| = {np.abs([policy(s) for s in xs]).max():.2f} N m")
    from gpslab.plots import phase_plot

    path = phase_plot(xs, goal=(np.pi, 0.0), path=args.out / "lqr_upright.png",
                      title="tracking LQR at the upright equilibrium", label="closed loop")
    print(f"phase plot: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
