"""Simple-pendulum tasks of thesis section 3.5, as Gymnasium environments.

Physics (3.5.1): ``tau = m l^2 thdd + b thd + m g l sin(th)``. The angle ``th`` is measured from
the hanging position: ``th = 0`` hangs down, ``th = pi`` is upright. One step of ``dt`` seconds
integrates with semi-implicit Euler by default (velocity first, then angle with the new
velocity) or classic RK4 with the torque held constant (``integrator="rk4"``). After each step
the angle is wrapped to [-pi, pi), the velocity clipped to [-max_speed, max_speed] (for the
semi-implicit step before the angle update, as in Gymnasium's pendulum, so the angle moves
with the clipped velocity) and the torque is always clipped to [-max_torque, max_torque]
before it acts.

Three registered tasks share this physics and differ only in their cost object:

================================== ================================================ ===========
id                                 cost (reward = -cost)                            thesis
================================== ================================================ ===========
gpslab/Pendulum-track-state-v0     :class:`TrackStateCost` (3 modes)                3.5.2, 3.5.3
gpslab/Pendulum-energy-v0          :class:`EnergyCost`                              3.5.4
gpslab/Pendulum-custom-behavior-v0 :class:`CustomBehaviorCost`                      3.5.5
================================== ================================================ ===========

Observation: ``[cos th, sin th, thd]`` (float32). Action: torque (N m), shape (1,). An episode
lasts ``horizon`` steps and then truncates; the last step's reward also carries the terminal
cost, so the episode return equals ``-J`` of the trajectory. ``info`` has the raw ``state``,
the time index ``t`` and the cost terms ``running_cost`` / ``terminal_cost``.

Example::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only",
                         horizon=137, max_torque=5.0)
    obs, info = env.reset(seed=0)                       # starts at (pi/2, 0)
    obs, reward, terminated, truncated, info = env.step([1.0])

Every env also implements :class:`gpslab.simulator.Simulator` (``get_state``, ``set_state``,
batched ``step_state``, ``state_difference``) and analytic ``dynamics_jacobians`` /
``dynamics_hessians`` for the semi-implicit Euler step, so iLQR and DDP can drive it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from gpslab.costs import Cost, NativeCost, RunningDerivatives, TerminalDerivatives
from gpslab.validation import as_array, check_horizon, check_positive, wrap_angle

__all__ = [
    "CustomBehaviorCost",
    "EnergyCost",
    "PendulumCustomBehaviorEnv",
    "PendulumEnergyEnv",
    "PendulumEnv",
    "PendulumPhysics",
    "PendulumTrackStateEnv",
    "TrackStateCost",
]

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


# ----------------------------------------------------------------------------------- costs ----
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
        super().__init__(goal=(0.0, speed), horizon=horizon, dt=dt, wc=wc)
        self.theta_band = check_positive("theta_band", theta_band)
        self.speed = check_positive("speed", speed, allow_zero=True)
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


# ------------------------------------------------------------------------------------- env ----
class PendulumEnv(gymnasium.Env):
    """Base pendulum environment (see module docstring); subclasses set the task cost.

    Parameters
    ----------
    horizon : int          episode length N (steps), >= 1
    max_torque : float     torque limit (N m); default 10 (the experiments that say so use 5)
    m, l, b, g, dt, max_speed, integrator : physics, see :class:`PendulumPhysics`
    start, goal : (2,)     (theta, theta_dot); default (pi/2, 0) and (pi, 0)
    start_noise : float    half-width (rad, rad/s) of uniform noise added to ``start`` at reset,
                           drawn from the env's seeded generator; default 0 (deterministic)
    render_mode : None | "rgb_array"

    ``reset(options={"state": (theta, theta_dot)})`` starts from a given state.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, *, horizon: int = 240, max_torque: float = 10.0, m: float = 1.0,
                 l: float = 1.0, b: float = 0.0, g: float = 9.81, dt: float = 0.01,
                 max_speed: float = 7.0, integrator: str = "semi_implicit",
                 start=(np.pi / 2, 0.0), goal=(np.pi, 0.0), start_noise: float = 0.0,
                 render_mode: str | None = None):
        self.physics = PendulumPhysics(m=m, l=l, b=b, g=g, dt=dt, max_speed=max_speed,
                                       max_torque=max_torque, integrator=integrator)
        self.horizon = check_horizon("horizon", horizon)
        self.start = as_array("start", start, shape=(2,))
        self.goal = as_array("goal", goal, shape=(2,))
        self.start_noise = check_positive("start_noise", start_noise, allow_zero=True)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.state_dim, self.action_dim = 2, 1
        self.dt = self.physics.dt
        self.action_low = np.array([-self.physics.max_torque])
        self.action_high = np.array([self.physics.max_torque])
        self.action_space = spaces.Box(-self.physics.max_torque, self.physics.max_torque, (1,),
                                       dtype=np.float32)
        high = np.array([1.0, 1.0, self.physics.max_speed], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.cost: Cost = self._make_cost()
        self._x = self.start.copy()
        self._t = 0

    def _make_cost(self) -> Cost:
        raise NotImplementedError

    # -- Simulator protocol ------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Current (theta, theta_dot), shape (2,)."""
        return self._x.copy()

    def set_state(self, state) -> None:
        """Set (theta, theta_dot); theta is wrapped, theta_dot must be finite."""
        x = as_array("state", state, shape=(2,))
        self._x = np.array([wrap_angle(x[0]), x[1]])

    def step_state(self, x, u) -> np.ndarray:
        """Batched transition (B, 2), (B, 1) -> (B, 2); pure (the env's state is untouched)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        single = x.ndim == 1
        x2, u2 = np.atleast_2d(x), np.atleast_2d(u).reshape(-1, 1)
        out = self.physics.step(x2, u2)
        return out[0] if single else out

    def state_difference(self, x1, x0) -> np.ndarray:
        """x1 - x0 with the angle difference wrapped to [-pi, pi)."""
        d = np.asarray(x1, dtype=float) - np.asarray(x0, dtype=float)
        d[..., 0] = wrap_angle(d[..., 0])
        return d

    def dynamics_jacobians(self, x, u):
        """Analytic A (B, 2, 2), B (B, 2, 1) (semi-implicit Euler only)."""
        return self.physics.jacobians(np.atleast_2d(x), np.atleast_2d(u).reshape(-1, 1))

    def dynamics_hessians(self, x, u):
        """Analytic second derivatives (semi-implicit Euler only); see :meth:`PendulumPhysics.hessians`."""
        return self.physics.hessians(np.atleast_2d(x), np.atleast_2d(u).reshape(-1, 1))

    def native_step(self):
        """Compiled one-step transition (:class:`gpslab.simulator.NativeStep`) of this physics.

        Lets optimisers compile whole rollouts (iLQR's forward pass); gives the states of
        :meth:`step_state` (same clipping and wrapping). Compiled with numba on first use and
        cached on disk.
        """
        from gpslab.simulator import NativeStep

        step, diff = _native_kernels()
        p = self.physics
        params = np.array([p.m, p.l, p.b, p.g, p.dt, p.max_speed, p.max_torque,
                           float(p.integrator == "rk4")])
        return NativeStep(step.ctypes, diff.ctypes, params)

    @staticmethod
    def state_from_observation(obs) -> np.ndarray:
        """(..., 3) observations [cos, sin, thd] -> (..., 2) states (theta, theta_dot)."""
        obs = np.asarray(obs, dtype=float)
        return np.stack([np.arctan2(obs[..., 1], obs[..., 0]), obs[..., 2]], axis=-1)

    def observation(self, x: np.ndarray | None = None) -> np.ndarray:
        """Observation [cos th, sin th, thd] (float32) of state x (default: the current one)."""
        x = self._x if x is None else np.asarray(x, dtype=float)
        return np.array([np.cos(x[0]), np.sin(x[0]), x[1]], dtype=np.float32)

    # -- Gymnasium API -------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset to ``start`` (plus ``start_noise``) or to ``options["state"]``; returns (obs, info)."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; supported: ['state']")
        if "state" in options:
            x = as_array("options['state']", options["state"], shape=(2,))
        else:
            x = self.start + self.np_random.uniform(-self.start_noise, self.start_noise, 2) \
                if self.start_noise > 0 else self.start.copy()
        self.set_state(x)
        self._t = 0
        return self.observation(), {"state": self.get_state(), "t": 0}

    def step(self, action):
        u = np.asarray(action, dtype=float).reshape(1, 1)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {action!r}")
        u = np.clip(u, self.action_low, self.action_high)
        x = self._x[None]
        t = np.array([self._t])
        running = float(self.cost.running(x, u, t)[0])
        self._x = self.physics.step(x, u)[0]
        self._t += 1
        truncated = self._t >= self.horizon
        terminal = float(self.cost.terminal(self._x[None])[0]) if truncated else 0.0
        info = {"state": self.get_state(), "t": self._t, "running_cost": running,
                "terminal_cost": terminal}
        return self.observation(), -(running + terminal), False, truncated, info

    def trajectory_metrics(self, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
        """Task metrics of a trajectory x (T+1, 2), u (T, 1): here the final state error.

        ``final_angle_error`` (rad, wrapped) and ``final_velocity_error`` (rad/s) are absolute
        differences to ``goal``; ``final_state_error`` is their Euclidean norm.
        """
        err = np.abs(self.state_difference(np.asarray(x)[-1], self.goal))
        return {"final_state_error": float(np.hypot(*err)), "final_angle_error": float(err[0]),
                "final_velocity_error": float(err[1])}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return _draw_pendulum(self._x[0], self.goal[0], self.physics.max_torque)


_NATIVE = None


def _native_kernels():
    """numba cfuncs (step, difference) of :class:`PendulumPhysics`, made once per process.

    Same operations in the same order as :meth:`PendulumPhysics.step` and
    :meth:`PendulumEnv.state_difference`; params = (m, l, b, g, dt, max_speed, max_torque, rk4).
    """
    global _NATIVE
    if _NATIVE is not None:
        return _NATIVE
    from numba import carray, cfunc, types

    ptr = types.CPointer(types.float64)
    sig = types.void(ptr, ptr, ptr, ptr)

    @cfunc(sig, cache=True)
    def _pendulum_step(xp, up, pp, outp):
        x, u, p, out = carray(xp, 2), carray(up, 1), carray(pp, 8), carray(outp, 2)
        m, l, b, g, dt, max_speed, max_torque = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        inertia = m * l**2
        th, thd = x[0], x[1]
        tau = min(max(u[0], -max_torque), max_torque)
        if p[7] == 0.0:
            thd_new = thd + dt * ((tau - b * thd - m * g * l * np.sin(th)) / inertia)
            thd_new = min(max(thd_new, -max_speed), max_speed)
            th_new = th + dt * thd_new
        else:
            k1t = thd
            k1v = (tau - b * thd - m * g * l * np.sin(th)) / inertia
            a2, v2 = th + 0.5 * dt * k1t, thd + 0.5 * dt * k1v
            k2t, k2v = v2, (tau - b * v2 - m * g * l * np.sin(a2)) / inertia
            a3, v3 = th + 0.5 * dt * k2t, thd + 0.5 * dt * k2v
            k3t, k3v = v3, (tau - b * v3 - m * g * l * np.sin(a3)) / inertia
            a4, v4 = th + dt * k3t, thd + dt * k3v
            k4t, k4v = v4, (tau - b * v4 - m * g * l * np.sin(a4)) / inertia
            th_new = th + dt / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
            thd_new = thd + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out[1] = min(max(thd_new, -max_speed), max_speed)
        out[0] = (th_new + np.pi) % (2.0 * np.pi) - np.pi

    @cfunc(sig, cache=True)
    def _pendulum_difference(ap, bp, pp, outp):
        a, b, out = carray(ap, 2), carray(bp, 2), carray(outp, 2)
        out[0] = (a[0] - b[0] + np.pi) % (2.0 * np.pi) - np.pi
        out[1] = a[1] - b[1]

    _NATIVE = (_pendulum_step, _pendulum_difference)
    return _NATIVE


_JACOBIAN_KERNEL = None


def _jacobian_kernel():
    """Compiled (numba) :meth:`PendulumPhysics.jacobians` of the semi-implicit step, made once.

    ``f(x (B, 2), u (B, 1), m, l, b, g, dt, inertia, max_speed, max_torque) -> A, B`` with the
    operations of the array formulas: d thd'/d(th, thd, u) zero where the velocity clip is
    active, d thd'/du zero where the torque clip is.
    """
    global _JACOBIAN_KERNEL
    if _JACOBIAN_KERNEL is not None:
        return _JACOBIAN_KERNEL
    from numba import njit

    @njit(cache=True)
    def _semi_implicit_jacobians(x, u, m, l, b, g, dt, inertia, max_speed, max_torque):
        n = x.shape[0]
        A = np.empty((n, 2, 2))
        B = np.empty((n, 2, 1))
        mgl = m * g * l
        kv = 1.0 - dt * b / inertia
        ku = dt / inertia
        for i in range(n):
            th, thd, tau = x[i, 0], x[i, 1], u[i, 0]
            active_u = 1.0 if abs(tau) <= max_torque else 0.0
            tc = tau
            if tc < -max_torque:
                tc = -max_torque
            if tc > max_torque:
                tc = max_torque
            thd_new = thd + dt * ((tc - b * thd - mgl * np.sin(th)) / inertia)
            free_v = 1.0 if abs(thd_new) <= max_speed else 0.0
            dv_dth = -dt * m * g * l * np.cos(th) / inertia * free_v
            dv_dthd = kv * free_v
            dv_du = ku * active_u * free_v
            A[i, 0, 0] = 1.0 + dt * dv_dth
            A[i, 0, 1] = dt * dv_dthd
            A[i, 1, 0] = dv_dth
            A[i, 1, 1] = dv_dthd
            B[i, 0, 0] = dt * dv_du
            B[i, 1, 0] = dv_du
        return A, B

    _JACOBIAN_KERNEL = _semi_implicit_jacobians
    return _JACOBIAN_KERNEL


_TRACK_DERIVATIVES = None


def _track_derivative_kernels():
    """Compiled (numba) running / terminal derivatives of :class:`TrackStateCost`, made once.

    Same operations as :meth:`TrackStateCost.running` / :meth:`TrackStateCost.terminal` and
    their derivative formulas, ``l = dt [wc/2 u^2 + s(t)/2 (wp_run e^2 + wv_run ed^2)]``:
    ``l_x = dt s(t) (wp_run e, wv_run ed)``, ``l_u = dt wc u``, diagonal Hessians, ``l_ux = 0``
    (params as :meth:`TrackStateCost._native_params`).
    """
    global _TRACK_DERIVATIVES
    if _TRACK_DERIVATIVES is not None:
        return _TRACK_DERIVATIVES
    from numba import njit

    @njit(cache=True)
    def _running(x, u, t, p):
        dt, wc, wp_run, wv_run, g0, g1, mode, horizon = p[0], p[1], p[2], p[3], p[6], p[7], \
            p[8], p[9]
        n = x.shape[0]
        l = np.empty(n)
        lx = np.empty((n, 2))
        lu = np.empty((n, 1))
        lxx = np.zeros((n, 2, 2))
        luu = np.empty((n, 1, 1))
        lux = np.zeros((n, 1, 2))
        dw = dt * wc
        for i in range(n):
            e = (x[i, 0] - g0 + np.pi) % (2.0 * np.pi) - np.pi
            ed = x[i, 1] - g1
            if mode == 0.0:  # intermediate
                sched = 1.0
            elif mode == 1.0:  # final_only
                sched = 0.0
            else:  # time_varying
                r = t[i] / horizon
                sched = r * r
            s = sched * dt
            lx[i, 0] = s * wp_run * e
            lx[i, 1] = s * wv_run * ed
            lxx[i, 0, 0] = s * wp_run
            lxx[i, 1, 1] = s * wv_run
            ui = u[i, 0]
            l[i] = dt * (0.5 * wc * (ui * ui) + 0.5 * sched * (wp_run * (e * e) + wv_run * (ed * ed)))
            lu[i, 0] = dw * ui
            luu[i, 0, 0] = dw
        return l, lx, lu, lxx, luu, lux

    @njit(cache=True)
    def _terminal(x, p):
        wp, wv, g0, g1 = p[4], p[5], p[6], p[7]
        n = x.shape[0]
        l = np.empty(n)
        lx = np.empty((n, 2))
        lxx = np.zeros((n, 2, 2))
        for i in range(n):
            e = (x[i, 0] - g0 + np.pi) % (2.0 * np.pi) - np.pi
            ed = x[i, 1] - g1
            lx[i, 0] = wp * e
            lx[i, 1] = wv * ed
            lxx[i, 0, 0] = wp
            lxx[i, 1, 1] = wv
            l[i] = 0.5 * (wp * (e * e) + wv * (ed * ed))
        return l, lx, lxx

    _TRACK_DERIVATIVES = (_running, _terminal)
    return _TRACK_DERIVATIVES


_NATIVE_TRACK_COST = None


def _native_track_cost_kernels():
    """numba cfuncs (running, terminal) of :class:`TrackStateCost`, made once per process.

    Same operations as :meth:`TrackStateCost.running` / :meth:`TrackStateCost.terminal`;
    params = (dt, wc, wp_run, wv_run, wp, wv, goal_th, goal_thd, mode index, horizon).
    """
    global _NATIVE_TRACK_COST
    if _NATIVE_TRACK_COST is not None:
        return _NATIVE_TRACK_COST
    from numba import carray, cfunc, types

    ptr = types.CPointer(types.float64)

    @cfunc(types.float64(ptr, ptr, types.int64, ptr), cache=True)
    def _track_running(xp, up, t, pp):
        x, u, p = carray(xp, 2), carray(up, 1), carray(pp, 10)
        dt, wc, wp_run, wv_run = p[0], p[1], p[2], p[3]
        e = (x[0] - p[6] + np.pi) % (2.0 * np.pi) - np.pi
        ed = x[1] - p[7]
        if p[8] == 0.0:  # intermediate
            s = 1.0
        elif p[8] == 1.0:  # final_only
            s = 0.0
        else:  # time_varying
            r = t / p[9]
            s = r * r
        return dt * (0.5 * wc * (u[0] * u[0]) + 0.5 * s * (wp_run * (e * e) + wv_run * (ed * ed)))

    @cfunc(types.float64(ptr, ptr), cache=True)
    def _track_terminal(xp, pp):
        x, p = carray(xp, 2), carray(pp, 10)
        e = (x[0] - p[6] + np.pi) % (2.0 * np.pi) - np.pi
        ed = x[1] - p[7]
        return 0.5 * (p[4] * (e * e) + p[5] * (ed * ed))

    _NATIVE_TRACK_COST = (_track_running, _track_terminal)
    return _NATIVE_TRACK_COST


def _draw_pendulum(theta: float, goal_theta: float, _max_torque: float, size: int = 256) -> np.ndarray:
    """A (size, size, 3) uint8 picture: pivot at the centre, rod and bob, goal angle as a faint line."""
    img = np.full((size, size, 3), 255, dtype=np.uint8)
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    c = size / 2.0
    r = 0.4 * size

    def segment(th, width, color):
        # theta = 0 points down in the picture (image y grows downwards)
        ex, ey = c + r * np.sin(th), c + r * np.cos(th)
        px, py = xx - c, yy - c
        dx, dy = ex - c, ey - c
        s = np.clip((px * dx + py * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        dist = np.hypot(px - s * dx, py - s * dy)
        img[dist <= width] = color
        return ex, ey

    segment(goal_theta, 1.0, (200, 200, 200))
    ex, ey = segment(theta, 0.03 * size, (204, 77, 77))
    img[np.hypot(xx - ex, yy - ey) <= 0.05 * size] = (120, 40, 40)
    img[np.hypot(xx - c, yy - c) <= 0.02 * size] = (0, 0, 0)
    return img


class PendulumTrackStateEnv(PendulumEnv):
    """Reach the goal state (default upright at rest): thesis 3.5.2, its extensions and 3.5.3.

    Extra kwargs (see :class:`TrackStateCost`): ``cost`` ("intermediate", "final_only",
    "time_varying"), ``wp``, ``wv``, ``wp_run``, ``wv_run``, ``wc``.
    """

    def __init__(self, *, cost: str = "intermediate", wp: float = 100.0, wv: float = 10.0,
                 wp_run: float = 10.0, wv_run: float = 1.0, wc: float = 0.01, **kwargs):
        self._cost_kwargs = dict(mode=cost, wp=wp, wv=wv, wp_run=wp_run, wv_run=wv_run, wc=wc)
        super().__init__(**kwargs)

    def _make_cost(self):
        return TrackStateCost(goal=self.goal, horizon=self.horizon, dt=self.dt, **self._cost_kwargs)


class PendulumEnergyEnv(PendulumEnv):
    """Reach the goal state's energy manifold (thesis 3.5.4).

    Extra kwargs (see :class:`EnergyCost`): ``we``, ``we_final``, ``wc``, ``energy_hessian``.
    """

    def __init__(self, *, we: float = 1.0, we_final: float = 10.0, wc: float = 0.01,
                 energy_hessian: str = "gauss_newton", horizon: int = 300, **kwargs):
        self._cost_kwargs = dict(we=we, we_final=we_final, wc=wc, hessian=energy_hessian)
        super().__init__(horizon=horizon, **kwargs)

    def _make_cost(self):
        return EnergyCost(physics=self.physics, goal=self.goal, horizon=self.horizon,
                          **self._cost_kwargs)

    def trajectory_metrics(self, x, u):
        """Final state error (see base class) plus ``final_energy_error`` (J), E(x_N) - E(goal)."""
        out = super().trajectory_metrics(x, u)
        out["final_energy_error"] = float(self.physics.energy(np.asarray(x)[-1:])[0]
                                          - self.cost.target_energy)
        return out

    def orbit_period(self, energy: float) -> float:
        """Period (s) of the passive motion at mechanical ``energy`` (J); inf on the separatrix.

        Below the upright energy the pendulum oscillates with amplitude th0
        (``T = 4 sqrt(I / (m g l)) K(sin^2(th0/2))``); above it, it rotates
        (``T = 2 sqrt(I / (m g l)) K(1/k^2) / k`` with ``k^2 = (E + m g l) / (2 m g l)``).
        """
        from scipy.special import ellipk

        p = self.physics
        mgl = p.m * p.g * p.l
        if mgl == 0:
            return float("inf")
        k2 = (energy + mgl) / (2 * mgl)  # sin^2(th0 / 2) for oscillations
        w = np.sqrt(mgl / p.inertia)
        if k2 <= 0:
            return 2 * np.pi / w
        if np.isclose(k2, 1.0, rtol=0, atol=1e-12):
            return float("inf")
        if k2 < 1:
            return float(4 / w * ellipk(k2))
        return float(2 / w * ellipk(1 / k2) / np.sqrt(k2))

    def goal_manifold(self, num: int = 400) -> np.ndarray:
        """Points (K, 2) of the goal-energy level set {E(x) = E(goal)} for phase plots (NaN-split)."""
        p = self.physics
        th = np.linspace(-np.pi, np.pi, num)
        v2 = 2 * (self.cost.target_energy + p.m * p.g * p.l * np.cos(th)) / p.inertia
        v = np.sqrt(np.clip(v2, 0, None))
        v[v2 < 0] = np.nan
        return np.concatenate([np.column_stack([th, v]), [[np.nan, np.nan]],
                               np.column_stack([th, -v])])


class PendulumCustomBehaviorEnv(PendulumEnv):
    """Swing within |theta| <= theta_band at speed |theta_dot| ~ speed (thesis 3.5.5).

    Extra kwargs (see :class:`CustomBehaviorCost`): ``theta_band``, ``speed``, ``wp``, ``wv``, ``wc``.
    """

    def __init__(self, *, theta_band: float = np.pi / 4, speed: float = 1.0, wp: float = 1000.0,
                 wv: float = 10.0, wc: float = 0.01, horizon: int = 167, **kwargs):
        self._cost_kwargs = dict(theta_band=theta_band, speed=speed, wp=wp, wv=wv, wc=wc)
        super().__init__(horizon=horizon, **kwargs)

    def _make_cost(self):
        return CustomBehaviorCost(horizon=self.horizon, dt=self.dt, **self._cost_kwargs)

    def trajectory_metrics(self, x, u):
        """Behaviour metrics over the second half of the trajectory (the cost ramps with t/N).

        ``in_band_fraction``: share of states with |theta| <= theta_band; ``speed_error``:
        mean | |theta_dot| - speed | (rad/s). There is no goal state, so no final state error.
        """
        x = np.asarray(x)[len(x) // 2:]
        c = self.cost
        return {"in_band_fraction": float(np.mean(np.abs(wrap_angle(x[:, 0])) <= c.theta_band)),
                "speed_error": float(np.mean(np.abs(np.abs(x[:, 1]) - c.speed)))}

    def behavior_region(self) -> tuple[float, float]:
        """(theta_band, speed): the target rectangle |theta| <= band, |theta_dot| = speed."""
        return self.cost.theta_band, self.cost.speed
