"""The task cost of ``gpslab/SUPERball-MJCF-v0``: roll along a heading (reward = -cost)."""

from __future__ import annotations

import numpy as np

from gpslab.costs import Cost, RunningDerivatives

__all__ = ["SuperballCost"]


class SuperballCost(Cost):
    """Running cost of rolling along a heading (reward = -cost).

    ``l(x, u, t) = -w_v * h . v_c(x) + w_u * mean_j ((u_j - u_ref_j) / span_j)^2``

    where ``v_c`` is the horizontal centroid velocity (m/s, the mean of the six rods' linear
    velocities: equal masses), ``h`` the unit heading (2,), ``u_ref`` the nominal control (nominal
    rest lengths, or zero velocity) and ``span`` the control range per cable. No terminal cost.
    Derivatives are analytic (the cost is linear in x and quadratic in u).

    Parameters
    ----------
    state_dim, action_dim : int
    heading : (2,) unit vector
    u_ref, u_span : (m,) arrays in control units
    velocity_weight, ctrl_weight : float >= 0
    vel_index : (6, 3) int, indices of the rods' linear velocities in x
    """

    def __init__(self, state_dim: int, action_dim: int, heading, u_ref, u_span,
                 velocity_weight: float = 1.0, ctrl_weight: float = 0.1, vel_index=None):
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.heading = np.asarray(heading, dtype=float)
        self.u_ref = np.asarray(u_ref, dtype=float)
        self.u_span = np.asarray(u_span, dtype=float)
        self.velocity_weight = float(velocity_weight)
        self.ctrl_weight = float(ctrl_weight)
        self.vel_index = np.asarray(vel_index)
        self.set_heading(self.heading)
        self._wu = 2.0 * self.ctrl_weight / (self.action_dim * self.u_span**2)

    def set_heading(self, heading) -> None:
        """Roll along the unit (2,) ``heading`` from now on."""
        self.heading = np.asarray(heading, dtype=float)
        # l is linear in x: gradient w.r.t. x is this constant vector
        g = np.zeros(self.state_dim)
        for i in range(6):
            g[self.vel_index[i, :2]] -= self.velocity_weight * self.heading / 6.0
        self._gx = g

    def centroid_velocity(self, x: np.ndarray) -> np.ndarray:
        """Centroid velocity (B, 3) in m/s from states (B, n)."""
        x = np.atleast_2d(x)
        return x[:, self.vel_index].mean(axis=1)

    def running(self, x: np.ndarray, u: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """(B, n), (B, m), (B,) -> (B,)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        forward = x @ self._gx
        du = (u - self.u_ref) / self.u_span
        return forward + (self.ctrl_weight / self.action_dim) * np.sum(du * du, axis=1)

    def forward_reward(self, x: np.ndarray) -> np.ndarray:
        """Velocity term ``w_v h . v_c`` (B,) of the reward."""
        return -(np.atleast_2d(x) @ self._gx)

    def running_derivatives(self, x, u, t=None) -> RunningDerivatives:
        """Analytic derivatives (see :class:`gpslab.costs.RunningDerivatives`)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        B, n, m = x.shape[0], self.state_dim, self.action_dim
        l = self.running(x, u, t)
        lx = np.broadcast_to(self._gx, (B, n)).copy()
        lu = self._wu * (u - self.u_ref)
        luu = np.broadcast_to(np.diag(np.broadcast_to(self._wu, (m,))), (B, m, m)).copy()
        return RunningDerivatives(l, lx, lu, np.zeros((B, n, n)), luu, np.zeros((B, m, n)))
