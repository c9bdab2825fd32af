"""Pendulum physics of thesis 3.5.1: the batched transition, its analytic derivatives, energy.

``tau = m l^2 thdd + b thd + m g l sin(th)`` with ``th = 0`` hanging down; see the package
docstring (:mod:`gpslab.envs.pendulum`) for the integrators, wrapping and clipping.
"""

from __future__ import annotations

import numpy as np

from gpslab.envs.pendulum.kernels import _jacobian_kernel
from gpslab.validation import check_positive, wrap_angle

__all__ = ["PendulumPhysics"]

_INTEGRATORS = ("semi_implicit", "rk4")


class PendulumPhysics:
    """Batched pendulum transition with the thesis's parameters (SI units).

    Parameters
    ----------
    m, l : float   mass (kg) and length (m), > 0
    b : float      viscous damping (N m s / rad), >= 0
    g : float      gravity (m/s^2), >= 0
    dt : float     step (s), > 0
    max_speed : float   |thd| bound (rad/s), > 0
    max_torque : float  |u| bound (N m), > 0
    integrator : "semi_implicit" | "rk4"
    """

    def __init__(self, *, m: float = 1.0, l: float = 1.0, b: float = 0.0, g: float = 9.81,
                 dt: float = 0.01, max_speed: float = 7.0, max_torque: float = 10.0,
                 integrator: str = "semi_implicit"):
        self.m = check_positive("m", m)
        self.l = check_positive("l", l)
        self.b = check_positive("b", b, allow_zero=True)
        self.g = check_positive("g", g, allow_zero=True)
        self.dt = check_positive("dt", dt)
        self.max_speed = check_positive("max_speed", max_speed)
        self.max_torque = check_positive("max_torque", max_torque)
        if integrator not in _INTEGRATORS:
            raise ValueError(f"integrator must be one of {_INTEGRATORS}, got {integrator!r}")
        self.integrator = integrator
        self.inertia = self.m * self.l**2

    def accel(self, th: np.ndarray, thd: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Angular acceleration (rad/s^2) from eq. 3.19."""
        return (u - self.b * thd - self.m * self.g * self.l * np.sin(th)) / self.inertia

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x (B, 2), u (B, 1) -> x' (B, 2); torque clipped, angle wrapped, velocity clipped."""
        th, thd = x[:, 0], x[:, 1]
        tau = np.clip(u[:, 0], -self.max_torque, self.max_torque)
        dt = self.dt
        if self.integrator == "semi_implicit":
            # velocity first, clipped, then the angle with the clipped velocity
            thd_new = np.clip(thd + dt * self.accel(th, thd, tau), -self.max_speed, self.max_speed)
            th_new = th + dt * thd_new
        else:
            k1t, k1v = thd, self.accel(th, thd, tau)
            k2t, k2v = thd + 0.5 * dt * k1v, self.accel(th + 0.5 * dt * k1t, thd + 0.5 * dt * k1v, tau)
            k3t, k3v = thd + 0.5 * dt * k2v, self.accel(th + 0.5 * dt * k2t, thd + 0.5 * dt * k2v, tau)
            k4t, k4v = thd + dt * k3v, self.accel(th + dt * k3t, thd + dt * k3v, tau)
            th_new = th + dt / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
            thd_new = thd + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        thd_new = np.clip(thd_new, -self.max_speed, self.max_speed)
        return np.stack([wrap_angle(th_new), thd_new], axis=1)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic A (B, 2, 2), B (B, 2, 1) of the semi-implicit step (inside the limits).

        Where the velocity clip or the torque clip is active the corresponding derivative is
        zero, exactly as the clipped map. Raises ``NotImplementedError`` for RK4 (use finite
        differences there).
        """
        if self.integrator != "semi_implicit":
            raise NotImplementedError("analytic Jacobians exist for the semi-implicit step only")
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        return _jacobian_kernel()(x, u, self.m, self.l, self.b, self.g, self.dt, self.inertia,
                                  self.max_speed, self.max_torque)

    def hessians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic f_xx (B, 2, 2, 2), f_uu (B, 2, 1, 1), f_ux (B, 2, 1, 2) of the semi-implicit step."""
        if self.integrator != "semi_implicit":
            raise NotImplementedError("analytic Hessians exist for the semi-implicit step only")
        th = x[:, 0]
        n = x.shape[0]
        d2v = self.dt * self.m * self.g * self.l * np.sin(th) / self.inertia
        fxx = np.zeros((n, 2, 2, 2))
        fxx[:, 1, 0, 0] = d2v
        fxx[:, 0, 0, 0] = self.dt * d2v
        return fxx, np.zeros((n, 2, 1, 1)), np.zeros((n, 2, 1, 2))

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Mechanical energy (J) 1/2 m l^2 thd^2 - m g l cos(th) of states (B, 2)."""
        x = np.atleast_2d(x)
        return 0.5 * self.inertia * x[:, 1] ** 2 - self.m * self.g * self.l * np.cos(x[:, 0])

