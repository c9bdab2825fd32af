"""The public entry points :func:`plan` and :func:`planned_cost`.

:func:`plan` builds the planner's settings (:class:`~gpslab.algos.planners.RRTSettings` or
:class:`~gpslab.algos.planners.SSTSettings`, where every default lives), checks the problem
against the simulator, runs the backend and turns its raw segment list into a replayed,
checked :class:`~gpslab.trajectory.Trajectory`.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from gpslab.algos.planners.numpy_backend import _TreePlanner
from gpslab.algos.planners.ompl_backend import _plan_ompl_rrt
from gpslab.algos.planners.problem import PlanningError, _make_problem, _Problem
from gpslab.algos.planners.settings import SETTINGS, PlannerSettings, SSTSettings, make_settings
from gpslab.settings import check_int
from gpslab.simulator import as_simulator
from gpslab.trajectory import Trajectory, open_loop_states

__all__ = ["plan", "planned_cost"]


def plan(env, planner: str = "rrt", *, start=None, goal=None, seed: int = 0,
         settings: PlannerSettings | Mapping[str, Any] | None = None,
         valid_fn: Callable[[np.ndarray], np.ndarray] | None = None,
         **options: Any) -> Trajectory:
    """Plan a state/control trajectory from ``start`` into the goal region with RRT or SST.

    Parameters
    ----------
    env : gymnasium env, env id, or :class:`~gpslab.simulator.Simulator`
        Anything :func:`gpslab.simulator.as_simulator` accepts.
    planner : "rrt" | "sst"
        Kinodynamic RRT (stops at the first solution) or Stable Sparse-RRT (asymptotically
        near-optimal in trajectory duration; keeps improving until the budget is spent unless
        ``stop_on_first``).
    start : (n,), optional
        Start state; default the simulator's current state (``get_state()``).
    goal : (n,), optional
        Goal state; default ``sim.goal`` (the pendulum's (pi, 0)). Must lie in the state bounds.
    seed : int >= 0
        Seeds OMPL's generator or the numpy generator; equal seeds give equal plans.
    settings : RRTSettings | SSTSettings | mapping, optional
        The planner's options (default: the class's defaults). A mapping (e.g. a Hydra node)
        is read by the class's ``from_dict``.
    valid_fn : callable (B, n) -> (B,) bool, optional
        Extra state validity (obstacles, joint limits); motions stop at the first invalid step.
    **options
        Any field of the planner's settings class, overriding ``settings``: ``goal_tolerance``,
        ``max_iterations``, ``time_budget``, ``horizon``, ``goal_bias``, ``min_duration``,
        ``max_duration``, ``goal_weights``, ``state_bounds``, ``angle_dims``, ``backend``,
        ``stop_on_first``, ``intermediate_states``, ``batch_size``, ``allow_approximate`` and,
        for SST, ``selection_radius``, ``pruning_radius``. Meanings, units and defaults are
        documented once, in :class:`~gpslab.algos.planners.PlannerSettings` and
        :class:`~gpslab.algos.planners.SSTSettings`.

    Returns
    -------
    Trajectory
        ``x`` (N+1, n), ``u`` (N, m) at the env's ``dt``; ``info`` has ``planner``, ``backend``,
        ``seed``, ``settings`` (the options that ran, as a dict), ``solved``,
        ``goal_distance``, ``iterations``, ``nodes``, ``terminated_by`` ("solved" |
        "iterations" | "time"), ``wall_time`` (s), ``planned_steps``, ``segments``,
        ``replay_error``, ``transitions`` (every simulator transition the planner and its replay
        evaluated) and, when the env's cost horizon equals N, ``cost``.

    Raises
    ------
    ValueError
        Bad settings (unknown planner/backend/key, non-positive budget or tolerance, goal or
        start outside the state bounds, durations out of order, wrong shapes), naming the
        offending key and value.
    PlanningError
        No trajectory reached the goal region within the budget (unless ``allow_approximate``).
    """
    s = make_settings(planner, settings, **options)
    seed = check_int("seed", seed, 0)
    backend = s.resolved_backend()
    intermediate = (backend == "numpy" if s.intermediate_states is None
                    else s.intermediate_states)
    # only SST has radii (the numpy tree planner never reads them when running RRT)
    sel, prune = s.resolved_radii() if isinstance(s, SSTSettings) else (None, None)

    prob = _make_problem(env, s, start=start, goal=goal, valid_fn=valid_fn)
    t0 = time.perf_counter()
    deadline = t0 + s.time_budget
    if backend == "ompl":
        raw = _plan_ompl_rrt(prob, seed=seed, goal_bias=s.goal_bias,
                             max_iterations=s.max_iterations, deadline=deadline,
                             intermediate=intermediate)
    else:
        raw = _TreePlanner(prob, sst=planner == "sst", seed=seed, goal_bias=s.goal_bias,
                           selection_radius=sel, pruning_radius=prune, batch_size=s.batch_size,
                           intermediate=intermediate).solve(
            max_iterations=s.max_iterations, deadline=deadline, stop_on_first=s.stop_on_first)
    wall = time.perf_counter() - t0

    if not raw["solved"] and not s.allow_approximate:
        raise PlanningError(
            f"{planner.upper()} ({backend}) found no trajectory into the goal region (tolerance "
            f"{prob.tol:g}) within max_iterations={s.max_iterations} / time_budget="
            f"{s.time_budget:g} s (stopped by {raw['terminated_by']}); nearest reached distance "
            f"{raw['goal_distance']:.3g}. Raise the budget or the tolerance, or pass "
            f"allow_approximate=True")
    traj = _to_trajectory(prob, raw, planner=planner, backend=backend, seed=seed,
                          horizon=s.horizon, wall=wall)
    traj.info["settings"] = s.to_dict()
    traj.info["transitions"] = int(prob.sim.num_transitions)  # tree growth and the replay
    return traj


class _SettingsDefault:
    """Shown as the default of the option keywords in ``plan``'s signature."""

    def __repr__(self) -> str:
        return "<settings default>"


def _plan_signature() -> inspect.Signature:
    """``plan``'s signature with the settings fields spelled out as keyword-only parameters.

    ``plan`` takes them through ``**options`` so that their defaults live only in the settings
    classes; the spelled-out signature lets ``inspect.signature`` users (``help``, IDEs, the
    CLI's key check in ``gpslab.scripts.train``) see every accepted key.
    """
    sig = inspect.signature(plan)
    params = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    names: list[str] = []
    for cls in SETTINGS.values():
        names += [n for n in cls.field_names() if n not in names]
    default = _SettingsDefault()
    params += [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=default)
               for n in names]
    return sig.replace(parameters=params)


plan.__signature__ = _plan_signature()  # type: ignore[attr-defined]


def planned_cost(env, traj: Trajectory) -> float:
    """Cost of ``traj`` under the env's task cost: ``sim.cost.total(traj.x, traj.u)``.

    Raises ``ValueError`` when the cost has a horizon (time-varying weights) different from the
    trajectory's, since the weights would then mean something else; make the env with
    ``horizon=traj.horizon`` first.
    """
    sim = as_simulator(env)
    h = getattr(sim.cost, "horizon", None)
    if h is not None and h != traj.horizon:
        raise ValueError(f"the env's cost has horizon {h} but the trajectory has {traj.horizon} "
                         f"steps; make the env with horizon={traj.horizon}")
    return float(sim.cost.total(traj.x, traj.u))


def _to_trajectory(prob: _Problem, raw: dict, *, planner, backend, seed, horizon, wall
                   ) -> Trajectory:
    """Expand held controls into one row per step, replay, check, pad/truncate."""
    sim = prob.sim
    m = prob.u_low.size
    steps = list(raw["steps"])
    controls = np.asarray(raw["controls"], dtype=float).reshape(-1, m)
    u = np.repeat(controls, steps, axis=0) if steps else np.zeros((0, m))
    planned = u.shape[0]
    if horizon is not None:
        if planned < horizon:
            hold = np.clip(np.zeros(m), prob.u_low, prob.u_high)
            u = np.concatenate([u, np.tile(hold, (horizon - planned, 1))])
        else:
            u = u[:horizon]
    x = open_loop_states(sim, prob.x0, u)
    # The planner's own node states must be the replayed states at the segment ends.
    ends = np.cumsum([0] + steps)
    keep = ends <= u.shape[0]
    diff = sim.state_difference(x[ends[keep]], np.asarray(raw["states"])[keep])
    replay_error = float(np.max(np.abs(diff))) if diff.size else 0.0
    if not replay_error <= 1e-6:
        raise RuntimeError(f"replaying the planned controls does not reproduce the planner's "
                           f"states (max error {replay_error:.3g}): is step_state deterministic?")
    info: dict[str, Any] = dict(
        planner=planner, backend=backend, seed=int(seed), solved=bool(raw["solved"]),
        goal=prob.goal.tolist(), goal_tolerance=prob.tol, goal_weights=prob.weights.tolist(),
        goal_distance=float(prob.goal_distance(x[-1])[0]),
        planned_goal_distance=float(raw["goal_distance"]), iterations=int(raw["iterations"]),
        nodes=int(raw["nodes"]), terminated_by=raw["terminated_by"], wall_time=float(wall),
        planned_steps=int(planned), horizon=int(u.shape[0]), segments=len(steps),
        replay_error=replay_error)
    h = getattr(getattr(sim, "cost", None), "horizon", None)
    if getattr(sim, "cost", None) is not None and (h is None or h == u.shape[0]):
        info["cost"] = float(sim.cost.total(x, u))
    return Trajectory(x, u, prob.dt, info)
