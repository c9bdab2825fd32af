"""The planning problem: state box, angle coordinates, goal region, control limits (thesis 3.5.3).

States live in a box (``state_bounds``); angle coordinates (found by probing
``state_difference``, or given as ``angle_dims``) wrap to [-pi, pi). Controls are sampled
uniformly within ``action_low``/``action_high`` and held for a whole number of env steps in
``[min_duration, max_duration]``. The goal region is
``d(x, goal) = sum_i w_i |x ⊖ goal|_i <= goal_tolerance`` (weighted L1 of the wrapped
difference, the same metric the trees use for nearest neighbours); default weights
``w_i = 2 pi / (high_i - low_i)`` put every coordinate in "radians of a full turn".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gpslab.algos.planners.settings import PlannerSettings
from gpslab.simulator import Simulator, as_simulator, counted
from gpslab.validation import as_array, wrap_angle

__all__ = ["PlanningError"]


class PlanningError(RuntimeError):
    """The planner found no trajectory into the goal region within its budget."""


@dataclass
class _Problem:
    """A checked planning problem (all arrays float64)."""

    sim: Simulator
    x0: np.ndarray          # (n,)
    goal: np.ndarray        # (n,)
    low: np.ndarray         # (n,) state bounds
    high: np.ndarray        # (n,)
    angle: np.ndarray       # (n,) bool: coordinate wraps to [-pi, pi)
    weights: np.ndarray     # (n,) metric weights
    tol: float
    u_low: np.ndarray       # (m,)
    u_high: np.ndarray      # (m,)
    dt: float
    min_d: int
    max_d: int
    valid_fn: Callable[[np.ndarray], np.ndarray] | None

    def goal_distance(self, x: np.ndarray) -> np.ndarray:
        """Weighted L1 distance (B,) of states x (B, n) to the goal, wrapped differences."""
        d = self.sim.state_difference(np.atleast_2d(x), self.goal[None])
        return np.abs(d) @ self.weights

    def valid(self, x: np.ndarray) -> np.ndarray:
        """(B,) bool: inside the state bounds and accepted by ``valid_fn``."""
        x = np.atleast_2d(x)
        ok = np.all(np.isfinite(x), axis=1)
        box = np.where(self.angle, True, (x >= self.low - 1e-12) & (x <= self.high + 1e-12))
        ok &= np.all(box, axis=1)
        if self.valid_fn is not None:
            ok &= np.asarray(self.valid_fn(x), dtype=bool).reshape(-1)
        return ok


def _detect_angles(sim, n: int) -> np.ndarray:
    """Coordinates whose ``state_difference`` wraps: the difference of +3 and -3 is not 6."""
    x1 = np.zeros((n, n))
    x0 = np.zeros((n, n))
    idx = np.arange(n)
    x1[idx, idx], x0[idx, idx] = 3.0, -3.0
    d = np.asarray(sim.state_difference(x1, x0), dtype=float)
    return np.abs(d[idx, idx] - (6.0 - 2.0 * np.pi)) < 1e-9


def _default_bounds(sim, n: int, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(sim, "state_low") and hasattr(sim, "state_high"):
        return (as_array("sim.state_low", sim.state_low, shape=(n,)),
                as_array("sim.state_high", sim.state_high, shape=(n,)))
    speed = getattr(getattr(sim, "physics", None), "max_speed", None)
    if n == 2 and angle[0] and not angle[1] and speed is not None:
        s = float(speed)
        return np.array([-np.pi, -s]), np.array([np.pi, s])
    raise ValueError(f"state_bounds is required for {type(sim).__name__}: it has no "
                     "state_low/state_high attributes to take them from")


def _make_problem(env, settings: PlannerSettings, *, start, goal,
                  valid_fn: Callable[[np.ndarray], np.ndarray] | None) -> _Problem:
    """Check ``start``/``goal`` and the env-dependent settings against the simulator.

    ``settings`` is already validated on its own; what needs the simulator (dimensions, the
    state box, whether start and goal lie in it) is checked here.
    """
    sim = counted(as_simulator(env))  # the plan's transitions are counted (info)
    n, m = int(sim.state_dim), int(sim.action_dim)
    if settings.angle_dims is None:
        angle = _detect_angles(sim, n)
    else:
        angle = np.zeros(n, dtype=bool)
        for i in settings.angle_dims:
            if not 0 <= i < n:
                raise ValueError(f"angle_dims entries must be in [0, {n}), got "
                                 f"{list(settings.angle_dims)}")
            angle[i] = True
    if settings.state_bounds is None:
        low, high = _default_bounds(sim, n, angle)
    else:
        sb = as_array("state_bounds", settings.state_bounds, shape=(2, n))
        low, high = sb[0].copy(), sb[1].copy()
    low = np.where(angle, -np.pi, low)
    high = np.where(angle, np.pi, high)
    if np.any(high <= low):
        raise ValueError(f"state_bounds must have low < high in every coordinate, got low {low}, "
                         f"high {high}")
    x0 = as_array("start", sim.get_state() if start is None else start, shape=(n,))
    if goal is None:
        if not hasattr(sim, "goal"):
            raise ValueError(f"goal is required: {type(sim).__name__} has no goal attribute")
        goal = sim.goal
    g = as_array("goal", goal, shape=(n,))
    x0 = np.where(angle, wrap_angle(x0), x0)
    g = np.where(angle, wrap_angle(g), g)
    for name, v in (("goal", g), ("start", x0)):
        out = ~angle & ((v < low) | (v > high))
        if np.any(out):
            i = int(np.flatnonzero(out)[0])
            raise ValueError(f"{name} {v.tolist()} lies outside the state bounds in coordinate {i} "
                             f"({v[i]:g} not in [{low[i]:g}, {high[i]:g}])")
    if settings.goal_weights is None:
        w = 2.0 * np.pi / (high - low)
    else:
        w = as_array("goal_weights", settings.goal_weights, shape=(n,))
    u_low = as_array("action_low", sim.action_low, shape=(m,))
    u_high = as_array("action_high", sim.action_high, shape=(m,))
    if np.any(u_high < u_low):
        raise ValueError(f"action_high must be >= action_low, got {u_low} and {u_high}")
    prob = _Problem(sim=sim, x0=x0, goal=g, low=low, high=high, angle=angle, weights=w,
                    tol=settings.goal_tolerance, u_low=u_low, u_high=u_high, dt=float(sim.dt),
                    min_d=settings.min_duration, max_d=settings.max_duration, valid_fn=valid_fn)
    if not prob.valid(x0)[0]:
        raise ValueError(f"start {x0.tolist()} is not a valid state (valid_fn rejects it)")
    return prob
