"""Sampling-based kinodynamic planners (RRT, SST) that initialise iLQR and TVLQR (thesis 3.5.3).

Section 3.5.3 of the thesis starts iLQR from the open-loop output of an RRT planner, so the
horizon and the initial controls need no hand tuning; chapter 4 tracks a planner's trajectory
with MDGPS, and SUPERball used the Stable Sparse-RRT (SST). :func:`plan` is the one entry point:

    import gymnasium, numpy as np, gpslab
    from gpslab.algos.planners import plan
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying", max_torque=5.0)
    traj = plan(env, "rrt", goal=(np.pi, 0.0), goal_tolerance=0.1, seed=0)
    traj.x.shape, traj.u.shape          # (N+1, 2), (N, 1), N chosen by the planner

The planners work on any environment that exposes :class:`gpslab.simulator.Simulator`
(state get/set, batched ``step_state``, ``state_difference``); nothing here is pendulum-specific.

Problem
    States live in a box (``state_bounds``); angle coordinates (found by probing
    ``state_difference``, or given as ``angle_dims``) wrap. Controls are sampled uniformly within
    ``action_low``/``action_high`` and held for a whole number of env steps, sampled uniformly
    in ``[min_duration, max_duration]``; a motion is propagated with the env's own ``step_state``
    one ``dt`` at a time, so the returned controls (each held k steps, expanded to one row per
    step) replay to exactly the returned states. The goal region is
    ``d(x, goal) = sum_i w_i |x ⊖ goal|_i <= goal_tolerance`` (weighted L1 of the wrapped
    difference, the same metric the trees use for nearest neighbours); default weights
    ``w_i = 2 pi / (high_i - low_i)`` put every coordinate in "radians of a full turn".

Backends
    ``rrt`` runs OMPL's ``ompl.control.RRT`` (the ``ompl`` PyPI wheel) with a Python state
    propagator that calls ``step_state`` and a ``GoalSampleableRegion`` subclass for the goal
    (so goal biasing works). ``sst`` runs the numpy implementation in this module:
    ``ompl.control.SST`` is declared by the 2.0.1 bindings but has no constructor
    (``TypeError: ompl._ompl.control.SST: no constructor defined!``) and planner parameters
    cannot be set either (``Planner.params()`` fails to convert ``ompl::base::ParamSet``).
    The numpy backend (KD-trees from :mod:`scipy.spatial`, periodic in the angle coordinates)
    also runs RRT (``backend="numpy"``), for environments where OMPL is unavailable; it
    propagates a batch of tree extensions through one batched ``step_state`` call per step.

Determinism
    Planning stops on an iteration budget (``max_iterations`` tree extensions), so a seed fixes
    the result on any machine; ``time_budget`` (seconds) is only a safety cap, and when it is
    what stops the search (``info["terminated_by"] == "time"``) the result depends on CPU
    speed. OMPL draws from a process-wide seed generator: :func:`plan` reseeds it
    (``ompl.util.RNG.setSeed``) before building each problem, and OMPL's control RRT runs in
    the calling thread (its termination condition is evaluated inline, not by a timer thread),
    so repeated calls with one seed give identical trees; a lock serialises OMPL plans started
    from several threads, which would otherwise interleave the generator's draws. (OMPL's
    multi-threaded planners are not used.) The numpy backend draws only from
    ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from gpslab.simulator import Simulator, as_simulator
from gpslab.trajectory import Trajectory, open_loop_states
from gpslab.validation import as_array, check_horizon, check_positive

__all__ = ["BACKENDS", "PLANNERS", "PlanningError", "plan", "planned_cost"]

PLANNERS = ("rrt", "sst")
BACKENDS = ("auto", "ompl", "numpy")

# Defaults, visible in one place (the Hydra init group mirrors them).
DEFAULTS: dict[str, Any] = dict(
    goal_tolerance=0.1,     # weighted-L1 radius of the goal region
    time_budget=30.0,       # s, wall-clock safety cap
    max_iterations=20_000,  # tree extensions: the deterministic budget
    goal_bias=0.05,         # probability of sampling the goal instead of a random state
    min_duration=1,         # steps a sampled control is held, at least
    max_duration=20,        # ... and at most
    selection_radius=None,  # SST best-near radius (metric units); None: 2 * goal_tolerance
    pruning_radius=None,    # SST witness radius (metric units); None: goal_tolerance / 2
    batch_size=16,          # numpy backend: tree extensions propagated per batched call
)


# OMPL's seed generator is process-wide: plans from several threads would interleave its draws.
_OMPL_LOCK = threading.Lock()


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


# ----------------------------------------------------------------------------- public API ----
def plan(env, planner: str = "rrt", *, start=None, goal=None,
         goal_tolerance: float = DEFAULTS["goal_tolerance"], goal_weights=None,
         time_budget: float = DEFAULTS["time_budget"],
         max_iterations: int = DEFAULTS["max_iterations"], seed: int = 0,
         horizon: int | None = None, goal_bias: float = DEFAULTS["goal_bias"],
         min_duration: int = DEFAULTS["min_duration"], max_duration: int = DEFAULTS["max_duration"],
         state_bounds=None, angle_dims: Sequence[int] | None = None, backend: str = "auto",
         selection_radius: float | None = DEFAULTS["selection_radius"],
         pruning_radius: float | None = DEFAULTS["pruning_radius"],
         stop_on_first: bool | None = None, intermediate_states: bool | None = None,
         batch_size: int = DEFAULTS["batch_size"],
         valid_fn: Callable[[np.ndarray], np.ndarray] | None = None,
         allow_approximate: bool = False) -> Trajectory:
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
        Goal state; default ``sim.goal`` (the pendulum's (pi, 0)). Must lie in ``state_bounds``.
    goal_tolerance : float > 0
        Radius of the goal region in the weighted L1 metric (default 0.1).
    goal_weights : (n,), optional
        Metric weights ``w`` (default ``2 pi / (high - low)`` per coordinate: for the pendulum
        with ``max_speed`` 7, ``w = (1, 0.449)``).
    time_budget : float > 0
        Wall-clock cap in seconds (default 30). A safety net only; see ``max_iterations``.
    max_iterations : int >= 1
        Tree extensions (samples) before the search stops: the deterministic budget
        (default 20000).
    seed : int >= 0
        Seeds OMPL's generator or the numpy generator; equal seeds give equal plans.
    horizon : int, optional
        Pad (holding zero control, clipped into the limits) or truncate the plan to exactly
        this many steps; default: the planner's own length.
    goal_bias : float in [0, 1]
        Probability of sampling the goal state as the tree's target (default 0.05).
    min_duration, max_duration : int
        Range (env steps, inclusive) of how long a sampled control is held (default 1..20).
    state_bounds : (2, n), optional
        ``(low, high)`` of the state box. Default: ``sim.state_low``/``sim.state_high`` when the
        simulator has them, else ``[-pi, pi]`` for angles and ``+-physics.max_speed`` for the
        velocity of a 2-state pendulum-like simulator; otherwise it must be given.
    angle_dims : sequence of int, optional
        Coordinates that wrap to [-pi, pi); default: found by probing ``state_difference``.
    backend : "auto" | "ompl" | "numpy"
        ``auto``: OMPL for RRT, numpy for SST (OMPL's SST cannot be constructed from Python).
    selection_radius, pruning_radius : float > 0, optional
        SST's best-near radius and witness (pruning) radius in metric units; default
        ``2 * goal_tolerance`` and ``goal_tolerance / 2`` (with OMPL's own defaults, 0.2 and
        0.1, the witness balls are as large as a 0.1 goal region and SST often never lands a
        representative inside it).
    stop_on_first : bool, optional
        Stop at the first solution (default True for RRT, False for SST).
    intermediate_states : bool, optional
        Check the goal at every step of a motion rather than at its end only. numpy backend:
        default True (a motion stops where it enters the goal region). OMPL backend: default
        False; True makes OMPL also add every intermediate state as a tree node (its
        ``setIntermediateStates``), about 10x the nodes and 3x the time here.
    batch_size : int >= 1
        numpy backend: extensions sampled against the same tree and propagated together.
    valid_fn : callable (B, n) -> (B,) bool, optional
        Extra state validity (obstacles, joint limits); motions stop at the first invalid step.
    allow_approximate : bool
        Return the trajectory ending nearest the goal instead of raising when none reaches it.

    Returns
    -------
    Trajectory
        ``x`` (N+1, n), ``u`` (N, m) at the env's ``dt``; ``info`` has ``planner``, ``backend``,
        ``seed``, ``solved``, ``goal_distance``, ``iterations``, ``nodes``, ``terminated_by``
        ("solved" | "iterations" | "time"), ``wall_time`` (s), ``planned_steps``, ``segments``,
        ``replay_error`` and, when the env's cost horizon equals N, ``cost``.

    Raises
    ------
    ValueError
        Bad settings (unknown planner/backend, non-positive budget or tolerance, goal or start
        outside the state bounds, durations out of order, wrong shapes).
    PlanningError
        No trajectory reached the goal region within the budget (unless ``allow_approximate``).
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "ompl" if planner == "rrt" else "numpy"
    if planner == "sst" and backend == "ompl":
        raise ValueError("backend='ompl' cannot run SST: ompl.control.SST has no constructor in "
                         "the OMPL 2.0.1 Python bindings; use backend='numpy' (the default)")
    time_budget = check_positive("time_budget", time_budget)
    max_iterations = _check_int("max_iterations", max_iterations, 1)
    seed = _check_int("seed", seed, 0)
    goal_bias = float(goal_bias)
    if not 0.0 <= goal_bias <= 1.0:
        raise ValueError(f"goal_bias must be in [0, 1], got {goal_bias!r}")
    batch_size = _check_int("batch_size", batch_size, 1)
    tol = check_positive("goal_tolerance", goal_tolerance)
    selection_radius = check_positive(
        "selection_radius", 2.0 * tol if selection_radius is None else selection_radius)
    pruning_radius = check_positive(
        "pruning_radius", 0.5 * tol if pruning_radius is None else pruning_radius)
    if horizon is not None:
        horizon = check_horizon("horizon", horizon)
    if stop_on_first is None:
        stop_on_first = planner == "rrt"
    if intermediate_states is None:
        intermediate_states = backend == "numpy"

    prob = _make_problem(env, start=start, goal=goal, goal_tolerance=goal_tolerance,
                         goal_weights=goal_weights, state_bounds=state_bounds,
                         angle_dims=angle_dims, min_duration=min_duration,
                         max_duration=max_duration, valid_fn=valid_fn)
    t0 = time.perf_counter()
    if backend == "ompl":
        raw = _plan_ompl_rrt(prob, seed=seed, goal_bias=goal_bias, max_iterations=max_iterations,
                             deadline=t0 + time_budget, intermediate=intermediate_states)
    else:
        raw = _TreePlanner(prob, sst=planner == "sst", seed=seed, goal_bias=goal_bias,
                           selection_radius=selection_radius, pruning_radius=pruning_radius,
                           batch_size=batch_size, intermediate=intermediate_states).solve(
            max_iterations=max_iterations, deadline=t0 + time_budget,
            stop_on_first=stop_on_first)
    wall = time.perf_counter() - t0

    if not raw["solved"] and not allow_approximate:
        raise PlanningError(
            f"{planner.upper()} ({backend}) found no trajectory into the goal region (tolerance "
            f"{prob.tol:g}) within max_iterations={max_iterations} / time_budget={time_budget:g} s "
            f"(stopped by {raw['terminated_by']}); nearest reached distance "
            f"{raw['goal_distance']:.3g}. Raise the budget or the tolerance, or pass "
            f"allow_approximate=True")
    return _to_trajectory(prob, raw, planner=planner, backend=backend, seed=seed,
                          horizon=horizon, wall=wall)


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


# ------------------------------------------------------------------------- problem set-up ----
def _check_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not float(value).is_integer() or int(value) < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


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


def _make_problem(env, *, start, goal, goal_tolerance, goal_weights, state_bounds, angle_dims,
                  min_duration, max_duration, valid_fn) -> _Problem:
    sim = as_simulator(env)
    n, m = int(sim.state_dim), int(sim.action_dim)
    if angle_dims is None:
        angle = _detect_angles(sim, n)
    else:
        angle = np.zeros(n, dtype=bool)
        for i in angle_dims:
            if not 0 <= int(i) < n:
                raise ValueError(f"angle_dims entries must be in [0, {n}), got {list(angle_dims)}")
            angle[int(i)] = True
    if state_bounds is None:
        low, high = _default_bounds(sim, n, angle)
    else:
        sb = as_array("state_bounds", state_bounds, shape=(2, n))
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
    x0 = np.where(angle, _wrap(x0), x0)
    g = np.where(angle, _wrap(g), g)
    for name, v in (("goal", g), ("start", x0)):
        out = ~angle & ((v < low) | (v > high))
        if np.any(out):
            i = int(np.flatnonzero(out)[0])
            raise ValueError(f"{name} {v.tolist()} lies outside the state bounds in coordinate {i} "
                             f"({v[i]:g} not in [{low[i]:g}, {high[i]:g}])")
    tol = check_positive("goal_tolerance", goal_tolerance)
    if goal_weights is None:
        w = 2.0 * np.pi / (high - low)
    else:
        w = as_array("goal_weights", goal_weights, shape=(n,))
        if np.any(w < 0) or not np.any(w > 0):
            raise ValueError(f"goal_weights must be >= 0 and not all zero, got {w.tolist()}")
    min_d = _check_int("min_duration", min_duration, 1)
    max_d = _check_int("max_duration", max_duration, 1)
    if max_d < min_d:
        raise ValueError(f"max_duration ({max_d}) must be >= min_duration ({min_d})")
    u_low = as_array("action_low", sim.action_low, shape=(m,))
    u_high = as_array("action_high", sim.action_high, shape=(m,))
    if np.any(u_high < u_low):
        raise ValueError(f"action_high must be >= action_low, got {u_low} and {u_high}")
    prob = _Problem(sim=sim, x0=x0, goal=g, low=low, high=high, angle=angle, weights=w, tol=tol,
                    u_low=u_low, u_high=u_high, dt=float(sim.dt), min_d=min_d, max_d=max_d,
                    valid_fn=valid_fn)
    if not prob.valid(x0)[0]:
        raise ValueError(f"start {x0.tolist()} is not a valid state (valid_fn rejects it)")
    return prob


def _wrap(a):
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------- OMPL backend ----
def _plan_ompl_rrt(prob: _Problem, *, seed: int, goal_bias: float, max_iterations: int,
                   deadline: float, intermediate: bool) -> dict[str, Any]:
    """Kinodynamic RRT through ``ompl.control.RRT``; returns the raw segment list."""
    try:
        import ompl.base as ob
        import ompl.control as oc
        import ompl.util as ou
    except ImportError as exc:  # pragma: no cover - ompl is a dependency
        raise ImportError("backend='ompl' needs the ompl package (pip install ompl); "
                          "backend='numpy' works without it") from exc

    with _OMPL_LOCK:
        return _ompl_rrt_locked(prob, ob, oc, ou, seed=seed, goal_bias=goal_bias,
                                max_iterations=max_iterations, deadline=deadline,
                                intermediate=intermediate)


def _ompl_rrt_locked(prob: _Problem, ob, oc, ou, *, seed, goal_bias, max_iterations, deadline,
                     intermediate) -> dict[str, Any]:
    sim, n, m = prob.sim, prob.x0.size, prob.u_low.size
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # setSeed logs an error once any RNG exists; it reseeds anyway
    try:
        # OMPL rejects seed 0; the generator hands out the per-object seeds from here on.
        ou.RNG.setSeed(seed + 1)
        # One SO2 or 1-D real-vector subspace per coordinate, weighted, makes OMPL's compound
        # distance exactly the weighted L1 metric of the goal region.
        space = ob.CompoundStateSpace()
        keep = [space]  # nanobind: keep every Python-side object alive until the end
        for i in range(n):
            if prob.angle[i]:
                sub = ob.SO2StateSpace()
            else:
                sub = ob.RealVectorStateSpace(1)
                b = ob.RealVectorBounds(1)
                b.setLow(float(prob.low[i]))
                b.setHigh(float(prob.high[i]))
                sub.setBounds(b)
                keep.append(b)
            space.addSubspace(sub, float(prob.weights[i]))
            keep.append(sub)
        space.setup()
        cspace = oc.RealVectorControlSpace(space, m)
        cb = ob.RealVectorBounds(m)
        for j in range(m):
            cb.setLow(j, float(prob.u_low[j]))
            # OMPL needs high > low; a pinned control gets a sliver that the env clips away.
            cb.setHigh(j, float(max(prob.u_high[j], prob.u_low[j] + 1e-12)))
        cspace.setBounds(cb)
        si = oc.SpaceInformation(space, cspace)
        keep += [cspace, cb, si]

        def to_x(s) -> np.ndarray:
            return np.array([space.getValueAddressAtIndex(s, i) for i in range(n)])

        def propagate(s, c, duration, result):
            x = to_x(s)[None]
            u = np.array([[c[j] for j in range(m)]])
            for _ in range(max(1, int(round(duration / prob.dt)))):
                x = sim.step_state(x, u)
            space.copyFromReals(result, [float(v) for v in x[0]])

        def is_valid(s) -> bool:
            return bool(prob.valid(to_x(s))[0])

        si.setStatePropagator(propagate)
        si.setStateValidityChecker(is_valid)
        si.setPropagationStepSize(prob.dt)
        si.setMinMaxControlDuration(prob.min_d, prob.max_d)
        si.setup()

        class _Goal(ob.GoalSampleableRegion):
            def distanceGoal(self, s):
                return float(prob.goal_distance(to_x(s))[0])

            def sampleGoal(self, s):
                space.copyFromReals(s, [float(v) for v in prob.goal])

            def maxSampleCount(self):
                return 1

        goal = _Goal(si)
        goal.setThreshold(prob.tol)
        ss = oc.SimpleSetup(si)
        start = space.allocState()
        space.copyFromReals(start, [float(v) for v in prob.x0])
        ss.setStartState(start)
        ss.setGoal(goal)
        rrt = oc.RRT(si)
        rrt.setGoalBias(goal_bias)
        rrt.setIntermediateStates(bool(intermediate))
        ss.setPlanner(rrt)
        keep += [goal, ss, rrt]

        count = [0, ""]

        def stop() -> bool:  # evaluated once per RRT iteration, in this thread
            if count[0] >= max_iterations:
                count[1] = "iterations"
                return True
            if time.perf_counter() > deadline:
                count[1] = "time"
                return True
            count[0] += 1
            return False

        ptc = ob.PlannerTerminationCondition(stop)
        keep.append(ptc)
        ss.solve(ptc)
        solved = bool(ss.haveExactSolutionPath())
        if ss.haveSolutionPath():
            path = ss.getSolutionPath()
            states = np.array([to_x(path.getState(i)) for i in range(path.getStateCount())])
            ctrl = path.getControls()
            controls = np.array([[c[j] for j in range(m)] for c in ctrl]).reshape(-1, m)
            steps = [int(round(d / prob.dt)) for d in path.getControlDurations()]
        else:  # stopped before the first extension: not even an approximate path
            states, controls, steps = prob.x0[None].copy(), np.zeros((0, m)), []
        data = ob.PlannerData(si)
        ss.getPlannerData(data)
        nodes = int(data.numVertices())

        keep.append(data)
    finally:
        ou.setLogLevel(level)
    dist = float(prob.goal_distance(states[-1])[0])
    return dict(states=states, controls=controls, steps=steps, solved=solved,
                goal_distance=dist, iterations=int(count[0]), nodes=nodes,
                terminated_by="solved" if solved else (count[1] or "iterations"))


# -------------------------------------------------------------------------- numpy backend ----
class _Index:
    """Nearest-neighbour index under the weighted, partly periodic L1 metric.

    Points are scaled by the weights (angles shifted to [0, 2 pi w)), so the metric is plain L1
    on a torus x box, which :class:`scipy.spatial.cKDTree` supports (``p=1``, ``boxsize``). New
    points go to a small buffer searched by brute force; the KD-tree is rebuilt when the buffer
    outgrows a quarter of the tree, so inserts stay amortised O(log N). Queries are batched.
    """

    def __init__(self, prob: _Problem, capacity: int):
        self.w = prob.weights
        self.angle = prob.angle
        self.box = np.where(self.angle, 2.0 * np.pi * self.w, 0.0)
        self.pts = np.empty((capacity, prob.x0.size))
        self.size = 0
        self.tree: cKDTree | None = None
        self.in_tree = 0

    def transform(self, x: np.ndarray) -> np.ndarray:
        """States (..., n) -> index coordinates (..., n)."""
        z = np.where(self.angle, np.mod(x + np.pi, 2.0 * np.pi), x) * self.w
        # mod can round up to exactly the period; cKDTree wants [0, box)
        return np.where(self.angle & (z >= self.box), 0.0, z)

    def pairwise(self, za: np.ndarray, zb: np.ndarray) -> np.ndarray:
        """Distances (A, B) between index coordinates za (A, n) and zb (B, n)."""
        d = np.abs(za[:, None, :] - zb[None, :, :])
        d = np.where(self.angle, np.minimum(d, self.box - d), d)
        return d.sum(axis=-1)

    def add(self, x: np.ndarray) -> int:
        if self.size == len(self.pts):
            self.pts = np.concatenate([self.pts, np.empty_like(self.pts)])
        self.pts[self.size] = self.transform(x)
        self.size += 1
        if self.size - self.in_tree > max(32, self.in_tree // 4):
            self.tree = cKDTree(self.pts[:self.size], boxsize=self.box, leafsize=16,
                                balanced_tree=False, compact_nodes=False)
            self.in_tree = self.size
        return self.size - 1

    def within(self, x: np.ndarray, r: float) -> list[np.ndarray]:
        """For each state of x (B, n), the indices of points within distance r."""
        z = self.transform(np.atleast_2d(x))
        out = [np.zeros(0, dtype=np.int64)] * len(z)
        if self.tree is not None:
            out = [np.asarray(o, dtype=np.int64)
                   for o in self.tree.query_ball_point(z, r, p=1.0)]
        if self.size > self.in_tree:
            near = self.pairwise(z, self.pts[self.in_tree:self.size]) <= r
            out = [np.concatenate([o, np.flatnonzero(nr) + self.in_tree])
                   for o, nr in zip(out, near, strict=True)]
        return out

    def nearest(self, x: np.ndarray, mask: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Index (B,) and distance (B,) of the nearest point to each state of x (B, n).

        With ``mask`` only points with ``mask[i]`` True count; index -1 where none does.
        """
        z = self.transform(np.atleast_2d(x))
        B = len(z)
        best = np.full(B, -1, dtype=np.int64)
        best_d = np.full(B, np.inf)
        if self.tree is not None:
            k = 1 if mask is None else min(16, self.in_tree)
            d, i = self.tree.query(z, k=k, p=1.0)
            d, i = d.reshape(B, k), i.reshape(B, k)
            ok = i < self.in_tree
            if mask is not None:
                ok &= mask[np.minimum(i, self.in_tree - 1)]
            has = ok.any(axis=1)
            j = np.argmax(ok, axis=1)
            best[has] = i[has, j[has]]
            best_d[has] = d[has, j[has]]
            if mask is not None and not has.all() and self.in_tree > k:
                # none of the k nearest qualifies: scan all qualifying points of the tree
                cand = np.flatnonzero(mask[:self.in_tree])
                rows = np.flatnonzero(~has)
                if cand.size:
                    dd = self.pairwise(z[rows], self.pts[cand])
                    jj = np.argmin(dd, axis=1)
                    best[rows] = cand[jj]
                    best_d[rows] = dd[np.arange(rows.size), jj]
        if self.size > self.in_tree:
            dd = self.pairwise(z, self.pts[self.in_tree:self.size])
            if mask is not None:
                dd = np.where(mask[self.in_tree:self.size][None], dd, np.inf)
            jj = np.argmin(dd, axis=1)
            dmin = dd[np.arange(B), jj]
            better = dmin < best_d
            best[better] = self.in_tree + jj[better]
            best_d[better] = dmin[better]
        return best, best_d


class _TreePlanner:
    """Kinodynamic RRT and SST (Li, Littlefield & Bekris 2016) on numpy arrays.

    Each iteration samples a target (the goal with probability ``goal_bias``, else uniform in
    the state box), selects a tree node (RRT: the nearest; SST: the lowest-cost active node
    within ``selection_radius``, else the nearest active one), samples a control uniformly in the
    limits and a duration in [min, max] steps, and propagates. SST keeps one representative per
    witness ball of ``pruning_radius`` (the cheapest node reaching it), deactivates the others
    and prunes inactive leaves, so the tree stays sparse. Node cost is the duration from the
    start (s). ``batch_size`` extensions are selected against the same tree and propagated by
    one batched ``step_state`` call per step; they are then inserted one by one.
    """

    def __init__(self, prob: _Problem, *, sst: bool, seed: int, goal_bias: float,
                 selection_radius: float, pruning_radius: float, batch_size: int,
                 intermediate: bool):
        self.p = prob
        self.sst = sst
        self.rng = np.random.default_rng(seed)
        self.goal_bias = goal_bias
        self.r_sel = selection_radius
        self.r_prune = pruning_radius
        self.batch = batch_size
        self.intermediate = intermediate
        cap = 1024
        n, m = prob.x0.size, prob.u_low.size
        self.x = np.empty((cap, n))
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.u = np.empty((cap, m))
        self.steps = np.zeros(cap, dtype=np.int64)
        self.cost = np.zeros(cap)
        self.children = np.zeros(cap, dtype=np.int64)
        self.active = np.zeros(cap, dtype=bool)
        self.alive = np.zeros(cap, dtype=bool)
        self.size = 0
        self.nodes = _Index(prob, cap)
        self.witness = _Index(prob, cap)
        self.rep = np.full(cap, -1, dtype=np.int64)  # representative node of each witness
        self._add(prob.x0, -1, np.zeros(m), 0)
        if sst:
            self.rep[self.witness.add(prob.x0)] = 0

    def _add(self, x, parent, u, steps) -> int:
        if self.size == len(self.x):
            for name in ("x", "parent", "u", "steps", "cost", "children", "active", "alive"):
                a = getattr(self, name)
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
        i = self.size
        self.x[i], self.parent[i], self.u[i], self.steps[i] = x, parent, u, steps
        self.cost[i] = 0.0 if parent < 0 else self.cost[parent] + steps * self.p.dt
        self.active[i] = self.alive[i] = True
        if parent >= 0:
            self.children[parent] += 1
        self.size += 1
        self.nodes.add(x)
        return i

    def _add_witness(self, x) -> int:
        w = self.witness.add(x)
        if w >= len(self.rep):
            self.rep = np.concatenate([self.rep, np.full_like(self.rep, -1)])
        self.rep[w] = -1
        return w

    def _sample_targets(self, k: int) -> np.ndarray:
        p = self.p
        t = self.rng.uniform(p.low, p.high, size=(k, p.x0.size))
        t[self.rng.random(k) < self.goal_bias] = p.goal
        return t

    def _select(self, targets: np.ndarray) -> np.ndarray:
        """Parent node (k,) for each target (k, n)."""
        if not self.sst:
            return self.nodes.nearest(targets)[0]
        active = self.active[:self.size]
        parents = np.full(len(targets), -1, dtype=np.int64)
        for j, near in enumerate(self.nodes.within(targets, self.r_sel)):
            near = near[active[near]]
            if near.size:
                parents[j] = near[np.argmin(self.cost[near])]
        rest = np.flatnonzero(parents < 0)
        if rest.size:
            parents[rest] = self.nodes.nearest(targets[rest], active)[0]
        return parents

    def _propagate(self, parents: np.ndarray):
        """Batched motions from ``parents``: end states, controls, valid steps, goal flags."""
        p = self.p
        k = parents.size
        u = self.rng.uniform(p.u_low, p.u_high, size=(k, p.u_low.size))
        steps = self.rng.integers(p.min_d, p.max_d + 1, size=k)
        x = self.x[parents].copy()
        n_ok = np.zeros(k, dtype=np.int64)      # valid steps taken
        running = np.ones(k, dtype=bool)
        in_goal = np.zeros(k, dtype=bool)
        for s in range(1, int(steps.max()) + 1):
            idx = np.flatnonzero(running)
            if idx.size == 0:
                break
            xn = p.sim.step_state(x[idx], u[idx])
            ok = p.valid(xn)
            running[idx[~ok]] = False  # stop at the last valid state
            idx, xn = idx[ok], xn[ok]
            x[idx] = xn
            n_ok[idx] = s
            if self.intermediate:
                hit = p.goal_distance(xn) <= p.tol
                in_goal[idx[hit]] = True
                running[idx[hit]] = False  # stop the motion in the goal region
            running[idx[steps[idx] <= s]] = False
        if not self.intermediate:
            in_goal = p.goal_distance(x) <= p.tol
        return x, u, n_ok, in_goal

    def _prune(self, i: int):
        """Remove inactive leaf i and, recursively, inactive ancestors left childless."""
        while i > 0 and not self.active[i] and self.children[i] == 0 and self.alive[i]:
            self.alive[i] = False
            par = int(self.parent[i])
            self.children[par] -= 1
            i = par

    def solve(self, *, max_iterations: int, deadline: float, stop_on_first: bool) -> dict:
        p = self.p
        best, best_cost = -1, np.inf
        closest, closest_d = 0, float(p.goal_distance(p.x0)[0])
        if closest_d <= p.tol:
            best, best_cost = 0, 0.0
        it, why = 0, "iterations"
        while it < max_iterations and not (stop_on_first and best >= 0):
            if time.perf_counter() > deadline:
                why = "time"
                break
            k = min(self.batch, max_iterations - it)
            parents = self._select(self._sample_targets(k))
            end, u, n_ok, in_goal = self._propagate(parents)
            dist = p.goal_distance(end)
            it += k
            if self.sst:
                w_near, w_d = self.witness.nearest(end)
                first_new = self.witness.size  # witnesses added in this batch: checked directly
            for j in range(k):
                par = int(parents[j])
                if n_ok[j] < p.min_d and not in_goal[j]:
                    continue  # the motion hit an invalid state too early
                if self.sst:
                    if not self.alive[par]:
                        continue  # pruned by an earlier extension of this batch
                    c_new = self.cost[par] + n_ok[j] * p.dt
                    w, wd = int(w_near[j]), float(w_d[j])
                    if self.witness.size > first_new:
                        dd = self.witness.pairwise(self.witness.transform(end[j:j + 1]),
                                                   self.witness.pts[first_new:self.witness.size])[0]
                        jj = int(np.argmin(dd))
                        if dd[jj] < wd:
                            w, wd = first_new + jj, float(dd[jj])
                    if wd > self.r_prune:
                        w = self._add_witness(end[j])
                    old = int(self.rep[w])
                    if old >= 0 and self.alive[old] and self.cost[old] <= c_new:
                        continue  # the witness's representative is cheaper: drop the motion
                    i = self._add(end[j], par, u[j], int(n_ok[j]))
                    self.rep[w] = i
                    if old >= 0 and self.alive[old]:
                        self.active[old] = False
                        self._prune(old)
                else:
                    i = self._add(end[j], par, u[j], int(n_ok[j]))
                if dist[j] < closest_d:
                    closest, closest_d = i, float(dist[j])
                if in_goal[j] and self.cost[i] < best_cost:
                    best, best_cost = i, float(self.cost[i])
        solved = best >= 0
        leaf = best if solved else closest
        chain = []
        while leaf >= 0:
            chain.append(leaf)
            leaf = int(self.parent[leaf])
        chain.reverse()
        states = self.x[chain]
        return dict(states=states, controls=self.u[chain[1:]],
                    steps=[int(self.steps[c]) for c in chain[1:]], solved=solved,
                    goal_distance=float(p.goal_distance(states[-1])[0]), iterations=it,
                    nodes=int(np.count_nonzero(self.alive[:self.size])),
                    terminated_by="solved" if solved and stop_on_first else why)


# --------------------------------------------------------------------------------- output ----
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
