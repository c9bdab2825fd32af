"""Initial local controllers of MDGPS, one per condition.

- ``"modelfree"``: no model at all, cbfinn/gps's ``init_lqr`` without one: zero gains, a
  constant mean control ``init_value`` and exploration noise of variance ``init_var``;
- ``"ilqr"``: iLQR on the simulator from each condition (zero or constant initial controls),
  its controller ``u = u_bar + K (x - x_bar)`` with the same exploration noise;
- ``"rrt"`` / ``"sst"``: the thesis setting (4.4.1): a kinodynamic plan from each condition
  (padded or cut to the horizon) initialises iLQR;
- ``"baseline"``: the env's own controller (``sim.baseline_policy()``, a batched
  ``f(x, t) -> u``; SUPERball: the scripted gait) rolled out once from each condition: its
  states and controls are the reference and the mean (zero gains), with the same exploration
  noise. The rollout goes through ``counted``, the algorithm's counted simulator;
- ``"mpc"``: closed-loop MPC from each condition (:mod:`gpslab.algos.mdgps.mpc_guide`): the
  rollouts through ``counted``, the planner's gains as the feedback.

Every transition the planners, MPC and iLQR spend is counted and returned (MDGPS adds it to its
``num_timesteps`` and to its ``planning_transitions``); rollouts through ``counted`` are the
system's samples (``rollout_transitions``).
"""

from __future__ import annotations

import numpy as np

from gpslab.lq import LinearGaussianController
from gpslab.validation import as_array

__all__ = ["condition_states", "initial_controllers"]


def condition_states(conditions, env, sim, seed: int | None) -> np.ndarray:
    """The conditions' initial states (C, n): ``conditions`` as given (C, n), or an int C: the
    states of C resets of ``env`` (or of the simulator's own ``reset``, without an env) with
    seeds ``seed, seed + 1, ...`` (None: unseeded)."""
    n = int(sim.state_dim)
    if isinstance(conditions, (int, np.integer)) and not isinstance(conditions, bool):
        if conditions < 1:
            raise ValueError(f"conditions must be >= 1, got {conditions!r}")
        reset = env.reset if env is not None else getattr(sim, "reset", None)
        if not callable(reset):
            raise ValueError(f"conditions={conditions!r} draws resets, and {type(sim).__name__} "
                             "has no env and no reset(); give the initial states (C, n)")
        x0s = []
        for c in range(int(conditions)):
            reset(seed=None if seed is None else seed + c)
            x0s.append(sim.get_state())
        return np.array(x0s)
    return np.ascontiguousarray(as_array("conditions", conditions, ndim=2, shape=(None, n)))


def _noise(T: int, m: int, var: float) -> np.ndarray:
    return np.broadcast_to(var * np.eye(m), (T, m, m)).copy()


def initial_controllers(sim, x0s: np.ndarray, T: int, settings, *, seed: int | None = None,
                        counted=None) -> tuple[list[LinearGaussianController], int, list[dict]]:
    """Controllers for the conditions ``x0s`` (C, n) over T steps.

    ``sim`` is the raw simulator (each iLQR or planner counts its own transitions through its
    own counted wrapper and they are returned as spent); ``counted`` the algorithm's counted
    simulator, which the baseline rollout steps (it counts them itself). Returns the
    controllers, the transitions spent outside ``counted`` and one info dict per condition
    (cost, iterations, plan length).
    """
    s = settings
    C, n = x0s.shape
    m = int(sim.action_dim)
    low = np.asarray(sim.action_low, dtype=float)
    high = np.asarray(sim.action_high, dtype=float)
    cov = _noise(T, m, s.init_var)
    if s.init == "modelfree":
        u = np.clip(np.full((T, m), s.init_value), low, high)
        ctrls = [LinearGaussianController(np.zeros((T, m, n)), np.zeros((T, m)),
                                          np.repeat(x0[None], T + 1, axis=0), u, cov)
                 for x0 in x0s]
        return ctrls, 0, [{} for _ in range(C)]
    if s.init == "mpc":
        from gpslab.algos.mdgps.mpc_guide import mpc_controllers

        return mpc_controllers(sim, counted if counted is not None else sim, x0s, T, s,
                               seed=seed)
    if s.init == "baseline":
        fn = getattr(sim, "baseline_policy", None)
        if not callable(fn):
            raise ValueError(f"init='baseline' needs the env's baseline_policy(); "
                             f"{type(sim).__name__} has none")
        from gpslab.sampling import sample

        run = sample(counted if counted is not None else sim, fn(), x0s, n_samples=1,
                     horizon=T, step_costs=False)
        ctrls = [LinearGaussianController(np.zeros((T, m, n)), np.zeros((T, m)), run.x[c, 0],
                                          run.u[c, 0], cov) for c in range(C)]
        return ctrls, 0, [{"baseline_cost": float(run.cost[c, 0])} for c in range(C)]
    from gpslab.algos.ilqr import ILQR

    ctrls, spent, infos = [], 0, []
    for c, x0 in enumerate(x0s):
        info: dict = {}
        init, extra = ("zeros", {}) if s.init_value == 0 else \
            ("constant", {"init_value": s.init_value})
        if s.init in ("rrt", "sst"):
            from gpslab.algos.planners import plan

            sim.set_state(x0)
            traj = plan(sim, s.init, start=x0, seed=(0 if seed is None else seed) + c,
                        horizon=T, max_iterations=s.planner_iterations, allow_approximate=True)
            spent += int(traj.info.get("transitions", 0))
            info.update(plan_steps=int(traj.info.get("planned_steps", T)),
                        plan_solved=bool(traj.info.get("solved", False)))
            init, extra = traj, {}
        model = ILQR(sim, horizon=T, init=init, x0=x0, max_iter=s.init_ilqr_iterations,
                     seed=seed, **extra).learn()
        spent += int(model.num_timesteps)
        info.update(ilqr_cost=float(model.cost), ilqr_iterations=int(model.n_iter))
        ctrls.append(LinearGaussianController(model.K, np.zeros((T, m)), model.x_bar,
                                              model.u_bar, cov))
        infos.append(info)
    return ctrls, spent, infos
