"""A linear system with a quadratic cost, for tests that compare against LQ theory (imported by
the tests: ``from linear_system import ...``; tests/ is on sys.path)."""

from __future__ import annotations

import numpy as np

from gpslab.costs import Cost, RunningDerivatives, TerminalDerivatives


def spd(rng, n, scale):
    """A random symmetric positive definite (n, n) matrix of size about ``scale``."""
    M = rng.standard_normal((n, n))
    return scale * (M @ M.T / n + 0.1 * np.eye(n))


class Quadratic(Cost):
    """0.5 x'Qx + 0.5 u'Ru per step, 0.5 x'Qf x at the end."""

    def __init__(self, Q, R, Qf):
        self.Q, self.R, self.Qf = Q, R, Qf
        self.state_dim, self.action_dim = Q.shape[0], R.shape[0]

    def running(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        return 0.5 * (np.einsum("bi,ij,bj->b", x, self.Q, x)
                      + np.einsum("bi,ij,bj->b", u, self.R, u))

    def terminal(self, x):
        x = np.atleast_2d(x)
        return 0.5 * np.einsum("bi,ij,bj->b", x, self.Qf, x)

    def running_derivatives(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        B, n, m = x.shape[0], x.shape[1], u.shape[1]
        rep = lambda M: np.broadcast_to(M, (B,) + M.shape).copy()  # noqa: E731
        return RunningDerivatives(self.running(x, u, t), x @ self.Q, u @ self.R, rep(self.Q),
                                  rep(self.R), np.zeros((B, m, n)))

    def terminal_derivatives(self, x):
        x = np.atleast_2d(x)
        return TerminalDerivatives(self.terminal(x), x @ self.Qf,
                                   np.broadcast_to(self.Qf, (x.shape[0],) + self.Qf.shape).copy())


class LinearSim:
    """x' = A x + B u (controls clipped to +-limit); the observation is the state. Its
    derivatives come from finite differences through ``step_state`` (every point a counted
    transition); :class:`ExactLinearSim` gives them exactly."""

    observation_is_state = True

    def __init__(self, A, B, cost, limit=np.inf):
        self.A, self.B, self.cost = A, B, cost
        self.state_dim, self.action_dim, self.dt = A.shape[0], B.shape[1], 0.1
        self.action_low = np.full(B.shape[1], -limit)
        self.action_high = np.full(B.shape[1], limit)
        self._x = np.zeros(A.shape[0])

    def get_state(self):
        return self._x.copy()

    def set_state(self, x):
        self._x = np.array(x, dtype=float)

    def step_state(self, x, u):
        u = np.clip(np.atleast_2d(u), self.action_low, self.action_high)
        return np.atleast_2d(x) @ self.A.T + u @ self.B.T

    def state_difference(self, a, b):
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


class ExactLinearSim(LinearSim):
    """:class:`LinearSim` with its exact Jacobians (no finite-difference error at any scale)."""

    def dynamics_jacobians(self, x, u):
        T = np.atleast_2d(x).shape[0]
        return np.broadcast_to(self.A, (T,) + self.A.shape).copy(), \
            np.broadcast_to(self.B, (T,) + self.B.shape).copy()
