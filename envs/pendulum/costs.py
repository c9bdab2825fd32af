"""Task costs of the pendulum tasks (thesis 3.5.2-3.5.5), with analytic derivatives.

One cost object per task serves both the env's reward (reward = -cost) and the optimisers.
:class:`TrackStateCost` also has compiled derivatives and a compiled
:class:`~gpslab.costs.NativeCost` (kernels in :mod:`gpslab.envs.pendulum.kernels`).
"""

from __future__ import annotations

import numpy as np

from gpslab.costs import Cost, NativeCost, RunningDerivatives, TerminalDerivatives
from gpslab.envs.pendulum.kernels import _native_track_cost_kernels, _track_derivative_kernels
from gpslab.envs.pendulum.physics import PendulumPhysics
from gpslab.validation import as_array, check_horizon, check_positive, wrap_angle

__all__ = ["CustomBehaviorCost", "EnergyCost", "TrackStateCost"]


class _PendulumCost(Cost):
    state_dim = 2
    action_dim = 1

    def __init__(self, *, goal, horizon: int, dt: float, wc: float):
        self.goal = as_array("goal", goal, shape=(2,))
        self.horizon = check_horizon("horizon", horizon)
        self.dt = check_positive("dt", dt)
        self.wc = check_positive("wc", wc, allow_zero=True)

    def _errors(self, x):
        x = np.atleast_2d(x)
        return wrap_angle(x[:, 0] - self.goal[0]), x[:, 1] - self.goal[1]


class TrackStateCost(_PendulumCost):
    """Goal-state tracking cost of 3.5.2 and its extensions (angle error wrapped).

    ``J = sum_{t<N} dt * [wc/2 u_t^2 + s(t)/2 (wp_run e_t^2 + wv_run ed_t^2)] + 1/2 (wp e_N^2 + wv ed_N^2)``

    with ``e = wrap(th - th_goal)``, ``ed = thd - thd_goal`` and the intermediate-weight
    schedule ``s(t)``: ``mode="final_only"`` -> 0 (extension 1), ``"intermediate"`` -> 1
    (3.5.2 / extension 2), ``"time_varying"`` -> (t/N)^2 (extension 3 and 3.5.3).
    Running terms carry ``dt`` so J approximates a time integral and weights do not change
    meaning with the step size; the 1/2 factors make the weights the Hessian entries.
    The thesis prints ``theta_N`` inside the intermediate terms of extensions 2 and 3, a typo
    for ``theta_t`` (as in 3.5.3); ``theta_t`` is used here.

    Weights (defaults): wp = 100, wv = 10 (final), wp_run = 10, wv_run = 1 (intermediate),
    wc = 0.01 (control).
    """

    MODES = ("intermediate", "final_only", "time_varying")

    def __init__(self, *, goal=(np.pi, 0.0), horizon: int = 240, dt: float = 0.01,
                 mode: str = "intermediate", wp: float = 100.0, wv: float = 10.0,
                 wp_run: float = 10.0, wv_run: float = 1.0, wc: float = 0.01):
        super().__init__(goal=goal, horizon=horizon, dt=dt, wc=wc)
        if mode not in self.MODES:
            raise ValueError(f"cost must be one of {self.MODES}, got {mode!r}")
        self.mode = mode
        self.wp = check_positive("wp", wp, allow_zero=True)
        self.wv = check_positive("wv", wv, allow_zero=True)
        self.wp_run = check_positive("wp_run", wp_run, allow_zero=True)
        self.wv_run = check_positive("wv_run", wv_run, allow_zero=True)

    def schedule(self, t: np.ndarray) -> np.ndarray:
        """Intermediate-weight factor s(t) for time indices t (B,)."""
        t = np.asarray(t, dtype=float)
        if self.mode == "final_only":
            return np.zeros_like(t)
        if self.mode == "intermediate":
            return np.ones_like(t)
        return (t / self.horizon) ** 2

    def running(self, x, u, t):
        e, ed = self._errors(x)
        s = self.schedule(t)
        return self.dt * (0.5 * self.wc * np.atleast_2d(u)[:, 0] ** 2
                          + 0.5 * s * (self.wp_run * e**2 + self.wv_run * ed**2))

    def terminal(self, x):
        e, ed = self._errors(x)
        return 0.5 * (self.wp * e**2 + self.wv * ed**2)

    def _compiled(self) -> bool:
        """True unless a subclass overrides the values the compiled kernels reproduce."""
        cls = type(self)
        return (cls.running is TrackStateCost.running and cls.terminal is TrackStateCost.terminal
                and cls.schedule is TrackStateCost.schedule)

    def running_derivatives(self, x, u, t):
        if not self._compiled():
            return self._running_derivatives_numpy(x, u, t)
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        u = np.ascontiguousarray(np.atleast_2d(u), dtype=float)
        t = np.asarray(t, dtype=float)
        if t.shape != (x.shape[0],):
            t = np.broadcast_to(t, (x.shape[0],))
        # one compiled loop with the operations of :meth:`running` and the formulas below
        run, _ = _track_derivative_kernels()
        return RunningDerivatives(*run(x, u, t, self._native_params()))

    def terminal_derivatives(self, x):
        if not self._compiled():
            return self._terminal_derivatives_numpy(x)
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        _, term = _track_derivative_kernels()
        return TerminalDerivatives(*term(x, self._native_params()))

    def _running_derivatives_numpy(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        e, ed = self._errors(x)
        s = self.schedule(t) * self.dt
        B = x.shape[0]
        lx = np.stack([s * self.wp_run * e, s * self.wv_run * ed], axis=1)
        lu = self.dt * self.wc * u
        lxx = np.zeros((B, 2, 2))
        lxx[:, 0, 0] = s * self.wp_run
        lxx[:, 1, 1] = s * self.wv_run
        luu = np.full((B, 1, 1), self.dt * self.wc)
        return RunningDerivatives(self.running(x, u, t), lx, lu, lxx, luu, np.zeros((B, 1, 2)))

    def _terminal_derivatives_numpy(self, x):
        x = np.atleast_2d(x)
        e, ed = self._errors(x)
        lxx = np.zeros((x.shape[0], 2, 2))
        lxx[:, 0, 0], lxx[:, 1, 1] = self.wp, self.wv
        return TerminalDerivatives(self.terminal(x), np.stack([self.wp * e, self.wv * ed], 1), lxx)

    def _native_params(self) -> np.ndarray:
        """(dt, wc, wp_run, wv_run, wp, wv, goal_th, goal_thd, mode index, horizon) of the
        compiled kernels, from the current attributes."""
        return np.array([self.dt, self.wc, self.wp_run, self.wv_run, self.wp, self.wv,
                         self.goal[0], self.goal[1], float(self.MODES.index(self.mode)),
                         float(self.horizon)])

    def native_cost(self) -> NativeCost | None:
        """Compiled :meth:`running` / :meth:`terminal` (:class:`gpslab.costs.NativeCost`).

        None for a subclass that overrides either (its compiled form would not match).
        """
        if not self._compiled():
            return None
        running, terminal = _native_track_cost_kernels()
        return NativeCost(running.ctypes, terminal.ctypes, self._native_params())


class EnergyCost(_PendulumCost):
    """Energy-manifold tracking cost of 3.5.4.

    ``J = sum_{t<N} dt * [we/2 (E(x_t) - E*)^2 + wc/2 u_t^2] + we_final/2 (E(x_N) - E*)^2``

    with ``E(x) = 1/2 m l^2 thd^2 - m g l cos(th)`` (J) and ``E* = E(goal)`` (upright at rest:
    ``E* = m g l``). Defaults: we = 1, we_final = 10, wc = 0.01. The thesis gives no formula;
    this is the squared energy error it describes.

    ``hessian="gauss_newton"`` (default) gives the state Hessian ``grad E grad E^T`` (PSD; the
    term ``(E - E*) hess E`` is dropped), ``"exact"`` the full one, which is indefinite away
    from the manifold. On the 3.5.4 experiment iLQR converges in 13 iterations with the
    Gauss-Newton Hessian and in 130 with the exact one, to the same cost.
    """

    HESSIANS = ("gauss_newton", "exact")

    def __init__(self, *, physics: PendulumPhysics, goal=(np.pi, 0.0), horizon: int = 300,
                 we: float = 1.0, we_final: float = 10.0, wc: float = 0.01,
                 hessian: str = "gauss_newton"):
        super().__init__(goal=goal, horizon=horizon, dt=physics.dt, wc=wc)
        if hessian not in self.HESSIANS:
            raise ValueError(f"energy_hessian must be one of {self.HESSIANS}, got {hessian!r}")
        self.hessian = hessian
        self.physics = physics
        self.we = check_positive("we", we, allow_zero=True)
        self.we_final = check_positive("we_final", we_final, allow_zero=True)
        self.target_energy = float(physics.energy(self.goal[None])[0])

    def _energy_derivs(self, x):
        p = self.physics
        x = np.atleast_2d(x)
        dE = p.energy(x) - self.target_energy
        grad = np.stack([p.m * p.g * p.l * np.sin(x[:, 0]), p.inertia * x[:, 1]], axis=1)
        hessE = np.zeros((x.shape[0], 2, 2))
        hessE[:, 0, 0] = p.m * p.g * p.l * np.cos(x[:, 0])
        hessE[:, 1, 1] = p.inertia
        # d2/dx2 of (E - E*)^2 / 2 = grad grad^T + (E - E*) hess(E)
        H = grad[:, :, None] * grad[:, None, :]
        if self.hessian == "exact":
            H = H + dE[:, None, None] * hessE
        return dE, grad * dE[:, None], H

    def running(self, x, u, t):
        dE = self.physics.energy(x) - self.target_energy
        return self.dt * (0.5 * self.we * dE**2 + 0.5 * self.wc * np.atleast_2d(u)[:, 0] ** 2)

    def terminal(self, x):
        return 0.5 * self.we_final * (self.physics.energy(x) - self.target_energy) ** 2

    def running_derivatives(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        _, g, H = self._energy_derivs(x)
        B = x.shape[0]
        w = self.dt * self.we
        return RunningDerivatives(self.running(x, u, t), w * g, self.dt * self.wc * u, w * H,
                                  np.full((B, 1, 1), self.dt * self.wc), np.zeros((B, 1, 2)))

    def terminal_derivatives(self, x):
        _, g, H = self._energy_derivs(x)
        return TerminalDerivatives(self.terminal(x), self.we_final * g, self.we_final * H)


class CustomBehaviorCost(_PendulumCost):
    """Custom-behaviour cost of 3.5.5: stay within |th| <= th_band while |thd| tracks speed.

    ``l(x, u, t) = dt * (t/N) * [wp/2 max(0, th^2 - th_band^2)^2 + wv/4 (thd^2 - speed^2)^2]
    + dt * wc/2 u^2``, no terminal cost. The thesis prints ``min(0, (th^2 - th_g^2)^2)``, which
    is identically zero (a square is never negative); its intent, penalising the angle only
    outside the band, is implemented with ``max(0, th^2 - th_band^2)^2``. Its band
    "pi/4 <= theta <= pi/4" is read as -pi/4 <= theta <= pi/4 (about the hanging position).
    Defaults: th_band = pi/4, speed = 1 rad/s, wp = 1000, wv = 10, wc = 0.01.
    """

    def __init__(self, *, horizon: int = 167, dt: float = 0.01, theta_band: float = np.pi / 4,
                 speed: float = 1.0, wp: float = 1000.0, wv: float = 10.0, wc: float = 0.01):
        speed = check_positive("speed", speed, allow_zero=True)  # before it becomes the goal
        super().__init__(goal=(0.0, speed), horizon=horizon, dt=dt, wc=wc)
        self.theta_band = check_positive("theta_band", theta_band)
        self.speed = speed
        self.wp = check_positive("wp", wp, allow_zero=True)
        self.wv = check_positive("wv", wv, allow_zero=True)

    def _terms(self, x, t):
        x = np.atleast_2d(x)
        th = wrap_angle(x[:, 0])
        thd = x[:, 1]
        s = self.dt * np.asarray(t, dtype=float) / self.horizon
        over = np.maximum(0.0, th**2 - self.theta_band**2)
        sp = thd**2 - self.speed**2
        return th, thd, s, over, sp

    def running(self, x, u, t):
        _, _, s, over, sp = self._terms(x, t)
        return s * (0.5 * self.wp * over**2 + 0.25 * self.wv * sp**2) \
            + self.dt * 0.5 * self.wc * np.atleast_2d(u)[:, 0] ** 2

    def running_derivatives(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        th, thd, s, over, sp = self._terms(x, t)
        B = x.shape[0]
        active = over > 0
        lx = np.stack([s * self.wp * over * 2 * th, s * self.wv * sp * thd], axis=1)
        lxx = np.zeros((B, 2, 2))
        lxx[:, 0, 0] = s * self.wp * np.where(active, 4 * th**2 + 2 * over, 0.0)
        lxx[:, 1, 1] = s * self.wv * (3 * thd**2 - self.speed**2)
        return RunningDerivatives(self.running(x, u, t), lx, self.dt * self.wc * u, lxx,
                                  np.full((B, 1, 1), self.dt * self.wc), np.zeros((B, 1, 2)))

    def terminal_derivatives(self, x):
        B = np.atleast_2d(x).shape[0]
        return TerminalDerivatives(np.zeros(B), np.zeros((B, 2)), np.zeros((B, 2, 2)))

