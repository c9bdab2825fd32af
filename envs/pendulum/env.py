"""The Gymnasium pendulum environments: :class:`PendulumEnv` and the three registered tasks.

See the package docstring (:mod:`gpslab.envs.pendulum`) for physics, tasks, observation,
action and episode.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from gpslab.costs import Cost
from gpslab.envs.pendulum.costs import CustomBehaviorCost, EnergyCost, TrackStateCost
from gpslab.envs.pendulum.kernels import _native_kernels
from gpslab.envs.pendulum.physics import PendulumPhysics
from gpslab.validation import as_array, check_horizon, check_positive, wrap_angle

__all__ = ["PendulumCustomBehaviorEnv", "PendulumEnergyEnv", "PendulumEnv",
           "PendulumTrackStateEnv"]


class PendulumEnv(gymnasium.Env):
    """Base pendulum environment (see :mod:`gpslab.envs.pendulum`); subclasses set the task cost.

    Parameters
    ----------
    horizon : int          episode length N (steps), >= 1
    max_torque : float     torque limit (N m); default 10 (the experiments that say so use 5)
    m, l, b, g, dt, max_speed, integrator : physics, see :class:`PendulumPhysics`
    start, goal : (2,)     (theta, theta_dot); default (pi/2, 0) and (pi, 0)
    start_noise : float    half-width (rad, rad/s) of uniform noise added to ``start`` at reset,
                           drawn from the env's seeded generator; default 0 (deterministic)
    time_feature : bool    append ``t / horizon`` (0 at reset, 1 at the end) to the observation
                           (4,): the time-to-go of the fixed-horizon task, which MDGPS's
                           time-indexed local controllers know, for a direct-policy-search
                           baseline (Pardo et al. 2018's time feature); default False
    render_mode : None | "rgb_array"

    ``reset(options={"state": (theta, theta_dot)})`` starts from a given state.

    Attributes
    ----------
    observation_is_state : bool
        False: the observation ``(cos th, sin th, thd)`` (3,) is not the state ``(th, thd)``
        (2,); :meth:`state_from_observation` maps one to the other, ``info["state"]`` holds it.
    jacobian_transitions : int
        Control-period transitions simulated per point of :meth:`dynamics_jacobians`: 0, the
        Jacobians are analytic (the same attribute on a simulating env counts its cost).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}
    observation_is_state = False
    jacobian_transitions = 0

    def __init__(self, *, horizon: int = 240, max_torque: float = 10.0, m: float = 1.0,
                 l: float = 1.0, b: float = 0.0, g: float = 9.81, dt: float = 0.01,
                 max_speed: float = 7.0, integrator: str = "semi_implicit",
                 start=(np.pi / 2, 0.0), goal=(np.pi, 0.0), start_noise: float = 0.0,
                 time_feature: bool = False, render_mode: str | None = None):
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
        if not isinstance(time_feature, (bool, np.bool_)):
            raise ValueError(f"time_feature must be true or false, got {time_feature!r}")
        self.time_feature = bool(time_feature)
        high = np.array([1.0, 1.0, self.physics.max_speed], dtype=np.float32)
        low = -high
        if self.time_feature:
            low = np.append(low, 0.0).astype(np.float32)
            high = np.append(high, 1.0).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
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

    def state_from_observation(self, obs) -> np.ndarray:
        """(..., 3) observations [cos, sin, thd] (with ``time_feature``: (..., 4), the time
        dropped: a state does not hold it) -> (..., 2) states (theta, theta_dot)."""
        try:
            obs = np.asarray(obs, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"obs must be an array of numbers, got {type(obs).__name__}") from None
        d = 4 if self.time_feature else 3
        if obs.ndim == 0 or obs.shape[-1] != d:
            what = "[cos theta, sin theta, theta_dot" + (", t / horizon]" if d == 4 else "]")
            raise ValueError(f"obs must have shape (..., {d}) = {what}, got {obs.shape}")
        return np.stack([np.arctan2(obs[..., 1], obs[..., 0]), obs[..., 2]], axis=-1)

    def action_to_control(self, action) -> np.ndarray:
        """Action (..., 1) -> control (..., 1): the identity (a float64 copy), both are torques
        in N m. Out-of-range torques are left to :meth:`step` / :meth:`step_state` to clip."""
        a = np.array(action, dtype=float)
        if a.ndim == 0 or a.shape[-1] != self.action_dim:
            raise ValueError(f"action must have shape (..., {self.action_dim}), got {a.shape}")
        return a

    def control_to_action(self, u) -> np.ndarray:
        """Control (..., 1) torque (N m) -> action (..., 1), clipped to [-max_torque, max_torque]."""
        u = np.asarray(u, dtype=float)
        if u.ndim == 0 or u.shape[-1] != self.action_dim:
            raise ValueError(f"u must have shape (..., {self.action_dim}), got {u.shape}")
        return np.clip(u, self.action_low, self.action_high)

    def observation(self, x: np.ndarray | None = None, t=None) -> np.ndarray:
        """Observation [cos th, sin th, thd] (float32) of state x (n,) or states (B, n) (default:
        the current state): (3,) or (B, 3); with ``time_feature`` also ``t / horizon`` (t: the
        time index, broadcast against the states; default the current one with the current
        state; required with given states, which carry no time)."""
        if x is not None and t is None and self.time_feature:
            raise ValueError("observation(x) of given states needs their time index t when "
                             "time_feature is on (for MDGPS use algo.time_input instead)")
        x = self._x if x is None else np.asarray(x, dtype=float)
        obs = np.stack([np.cos(x[..., 0]), np.sin(x[..., 0]), x[..., 1]], axis=-1)
        if self.time_feature:
            tt = np.broadcast_to(np.asarray(self._t if t is None else t, dtype=float)
                                 / self.horizon, obs.shape[:-1])
            obs = np.concatenate([obs, tt[..., None]], axis=-1)
        return obs.astype(np.float32)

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
        """One control period with torque ``action`` (1,) in N m (a scalar or (1, 1) is taken
        too), clipped to ``[-max_torque, max_torque]``; returns Gymnasium's 5-tuple."""
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"action must be a number or an array of shape (1,), got "
                            f"{action!r}") from None
        if a.size != 1:
            raise ValueError(f"action must have shape (1,) (one torque in N m), got shape "
                             f"{a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {action!r}")
        u = a.reshape(1, 1)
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
