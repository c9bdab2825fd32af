"""MPC's planners behind one interface (in the style of MJPC), and what they plan on.

:class:`gpslab.algos.MPC` keeps the episode loop (the time index, the warm start by shifting
the last plan, the per-step figures); at every control step it asks its planner for a plan of
the window from the current state::

    u, cost, iterations = planner.plan(x, t, u_start, cold=cold, deadline=deadline, init=init)

- ``x`` (n,): the current simulator state; ``t``: the episode step (the window cost's time
  offset); ``u_start`` (H, m): the controls to start from (the shifted previous plan, or the
  ``init`` controls at a cold start); ``cold``: an episode's first step (``first_iterations``
  instead of ``iterations_per_step``); ``deadline``: a ``time.perf_counter()`` value after which
  no further iteration starts (None: none); ``init`` (H, m): the cold-start controls, for a
  planner to start afresh from when ``u_start`` fails.
- returns the plan ``u`` (H, m) (within the control limits), its window cost and the
  iterations run; ``planner.x_plan`` (H+1, n) and ``planner.u_plan`` (H, m) are the last plan's
  states and controls, ``planner.cost`` its window cost, ``planner.gain`` (m, n) the feedback
  gain of the plan's first step where the planner has one (iLQR's ``K_0`` about ``x``), else
  None.

Two planners implement it: :class:`ILQRPlanner` (the inner :class:`gpslab.algos.ILQR`
restarted on ``u_start``) and :class:`gpslab.algos.sampling_planner.SamplingPlanner`
(derivative-free). Both plan on a :class:`PlanningModel` (the env's simulator with the
:class:`WindowCost`) behind the one counted simulator, so every transition is counted once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.algos.ilqr import ILQR, ILQRDivergenceError
from gpslab.costs import Cost, RunningDerivatives, TerminalDerivatives

__all__ = ["ILQRPlanner", "Planner", "PlanningModel", "WindowCost"]


class WindowCost(Cost):
    """The task cost over a planning window that starts at episode step ``t0``.

    ``running(x, u, t) = base.running(x, u, t0 + t)``; the terminal term is the base cost's
    (``mode="cost"``), the quadratic cost-to-go ``dx' P dx`` with ``dx = x (-) goal``
    (``mode="lqr"``), or zero (``mode="none"``). Shapes as :class:`gpslab.costs.Cost`.
    """

    def __init__(self, base: Cost, mode: str, *, difference=None, goal: np.ndarray | None = None,
                 P: np.ndarray | None = None):
        self.base, self.mode = base, mode
        self.state_dim, self.action_dim = base.state_dim, base.action_dim
        self.horizon = getattr(base, "horizon", None)
        self.fd_eps = getattr(base, "fd_eps", Cost.fd_eps)
        self.difference, self.goal, self.P = difference, goal, P
        self.t0 = 0

    def _t(self, t):
        return np.asarray(t) + self.t0 if self.t0 else t

    def running(self, x, u, t):
        return self.base.running(x, u, self._t(t))

    def running_derivatives(self, x, u, t) -> RunningDerivatives:
        return self.base.running_derivatives(x, u, self._t(t))

    def _dx(self, x):
        x = np.atleast_2d(np.asarray(x, dtype=float))
        g = np.broadcast_to(self.goal, x.shape)
        return self.difference(x, g) if self.difference is not None else x - g

    def terminal(self, x):
        if self.mode == "cost":
            return self.base.terminal(x)
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.mode == "none":
            return np.zeros(x.shape[0])
        dx = self._dx(x)
        return np.einsum("bi,ij,bj->b", dx, self.P, dx)

    def terminal_derivatives(self, x) -> TerminalDerivatives:
        if self.mode == "cost":
            return self.base.terminal_derivatives(x)
        x = np.atleast_2d(np.asarray(x, dtype=float))
        B, n = x.shape
        if self.mode == "none":
            return TerminalDerivatives(np.zeros(B), np.zeros((B, n)), np.zeros((B, n, n)))
        dx = self._dx(x)
        return TerminalDerivatives(np.einsum("bi,ij,bj->b", dx, self.P, dx), 2.0 * dx @ self.P,
                                   np.broadcast_to(2.0 * self.P, (B, n, n)).copy())

    def native_cost(self):
        # the compiled cost counts time from 0 and knows only the base's terminal term
        if self.t0 == 0 and self.mode == "cost":
            return self.base.native_cost()
        return None


class PlanningModel:
    """The env's simulator with the window cost: what a planner plans on. Everything but
    ``cost`` is the simulator's; it is a simulator, not an env (no ``unwrapped``)."""

    def __init__(self, sim: Any, cost: WindowCost):
        self._sim, self.cost = sim, cost

    def __getattr__(self, name: str) -> Any:
        if name in ("unwrapped", "env", "_sim"):
            raise AttributeError(name)
        return getattr(self._sim, name)

    def __repr__(self) -> str:
        return f"{type(self._sim).__name__} (planning window)"


class Planner:
    """The interface of MPC's planners (see the module docstring).

    Parameters
    ----------
    sim : the counted :class:`PlanningModel` every rollout goes through.
    cost : the :class:`WindowCost` it carries (the planner sets its time offset ``t0``).

    Attributes
    ----------
    name : str, the ``planner`` setting that selects it.
    x_plan (H+1, n), u_plan (H, m) : the last plan's states and controls (None before any).
    cost : float, the last plan's window cost (NaN before any).
    gain : (m, n) or None, the last plan's first-step feedback gain, ``u ~ u_plan[0] + gain
        (x' (-) x)`` for a state x' near the planned-from x (None: the planner has none).
    """

    name = ""

    def __init__(self, sim: Any, cost: WindowCost):
        self.sim, self.window_cost = sim, cost
        self.x_plan: np.ndarray | None = None
        self.u_plan: np.ndarray | None = None
        self.cost = float("nan")
        self.gain: np.ndarray | None = None

    def plan(self, x: np.ndarray, t: int, u_start: np.ndarray, *, cold: bool,
             deadline: float | None, init: np.ndarray) -> tuple[np.ndarray, float, int]:
        """The plan (H, m) of the window from state ``x`` (n,) at episode step ``t``, its window
        cost and the iterations run (arguments: see the module docstring)."""
        raise NotImplementedError


class ILQRPlanner(Planner):
    """The inner :class:`gpslab.algos.ILQR`, restarted at every step on the rollout of
    ``u_start`` from the current state (:meth:`gpslab.algos.ILQR.restart`) and run for its own
    iterations; when that rollout is not finite, restarted from ``init`` instead.

    Parameters
    ----------
    sim, cost : see :class:`Planner`.
    settings : :class:`gpslab.algos.mpc_settings.MPCSettings` (window, iterations, ``ilqr``).
    seed : int or None, the inner ILQR's seed.

    Attributes
    ----------
    ilqr : the inner ILQR (its ``x_bar``, ``u_bar`` are the last plan).
    """

    name = "ilqr"

    def __init__(self, sim: Any, cost: WindowCost, settings: Any, seed: int | None = None):
        super().__init__(sim, cost)
        self._first_settings = settings.ilqr_settings(settings.first_iterations)
        self._step_settings = settings.ilqr_settings(settings.iterations_per_step)
        self.ilqr = ILQR(sim, settings=self._step_settings, seed=seed, _init_setup_model=False)

    def plan(self, x: np.ndarray, t: int, u_start: np.ndarray, *, cold: bool,
             deadline: float | None, init: np.ndarray) -> tuple[np.ndarray, float, int]:
        """:meth:`Planner.plan` by iLQR iterations from ``u_start``."""
        il = self.ilqr
        self.window_cost.t0 = t
        il.settings = self._first_settings if cold else self._step_settings
        try:
            il.restart(x, u_start)
        except ILQRDivergenceError:
            if u_start is init:
                raise
            il.restart(x, init)  # the shifted plan runs into NaN: start afresh
        il.learn(deadline=deadline)
        self.x_plan, self.u_plan, self.cost = il.x_bar, il.u_bar, float(il.cost)
        self.gain = il.K[0].copy()  # the final plan's gains (ILQR._final_gains)
        return il.u_bar.copy(), self.cost, int(il.n_iter)
