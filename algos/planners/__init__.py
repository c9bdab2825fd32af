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

Modules
    :mod:`~gpslab.algos.planners.settings`  :class:`RRTSettings`, :class:`SSTSettings`: every
        option with its default, type and range, once (light: imported by the Hydra configs).
    :mod:`~gpslab.algos.planners.problem`  the problem: state box, wrapped angle coordinates,
        the weighted-L1 goal region, control limits; :class:`PlanningError`.
    :mod:`~gpslab.algos.planners.ompl_backend`  RRT through ``ompl.control.RRT``.
    :mod:`~gpslab.algos.planners.numpy_backend`  RRT and SST on numpy arrays and KD-trees.
    :mod:`~gpslab.algos.planners.api`  :func:`plan` and :func:`planned_cost`.

Motions
    A control sampled within ``action_low``/``action_high`` is held for a whole number of env
    steps and propagated with the env's own ``step_state`` one ``dt`` at a time, so the
    returned controls (each held k steps, expanded to one row per step) replay to exactly the
    returned states; every call checks this (``info["replay_error"]``).

Backends
    ``rrt`` runs OMPL by default; ``sst`` runs the numpy backend, because ``ompl.control.SST``
    has no constructor in the 2.0.1 bindings. The numpy backend also runs RRT
    (``backend="numpy"``), for environments where OMPL is unavailable.

Determinism
    Planning stops on an iteration budget (``max_iterations`` tree extensions), so a seed fixes
    the result on any machine; ``time_budget`` (seconds) is only a safety cap, and when it is
    what stops the search (``info["terminated_by"] == "time"``) the result depends on CPU
    speed. See :mod:`~gpslab.algos.planners.ompl_backend` for how OMPL's process-wide generator
    is kept deterministic across calls and threads.

The implementation (``plan``, ``planned_cost``, ``PlanningError``) is imported on first use, so
that importing :mod:`gpslab.algos.planners.settings` (as the Hydra configs do) stays cheap.
"""

from __future__ import annotations

from gpslab.algos.planners.settings import (
    BACKENDS,
    DEFAULTS,
    PLANNERS,
    SETTINGS,
    PlannerSettings,
    RRTSettings,
    SSTSettings,
    make_settings,
    register_configs,
)

__all__ = [
    "BACKENDS",
    "DEFAULTS",
    "PLANNERS",
    "SETTINGS",
    "PlannerSettings",
    "PlanningError",
    "RRTSettings",
    "SSTSettings",
    "make_settings",
    "plan",
    "planned_cost",
    "register_configs",
]

_LAZY = {
    "plan": "gpslab.algos.planners.api",
    "planned_cost": "gpslab.algos.planners.api",
    "PlanningError": "gpslab.algos.planners.problem",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module 'gpslab.algos.planners' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
