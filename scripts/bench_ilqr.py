"""Benchmark: gpslab's iLQR against crocoddyl's Box-FDDP on experiment 2's pendulum swing-up.

Run::

    python -m gpslab.scripts.bench_ilqr                 # 20 warm repeats, N = 137, |u| <= 5
    python -m gpslab.scripts.bench_ilqr --repeats 50 --json bench.json
    python -m gpslab.scripts.bench_ilqr --repeats 10 --horizons 78 100 137 180 240   # sweep

Both solvers get the identical problem:

* **System**: 1-DOF pendulum, m = 1 kg, l = 1 m, g = 9.81 m/s^2, no damping;
  ``th = 0`` hangs down, ``th = pi`` is upright.
* **Dynamics** (semi-implicit Euler, dt = 0.01 s)::

      thd' = thd + dt * (u - m g l sin th) / (m l^2)
      th'  = th  + dt * thd'

  gpslab: ``gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only", horizon=N,
  max_torque=U)``; its ``step_state`` also wraps th and clips |thd| <= 7 rad/s (the clip is
  never active on either solution; the table's "peak speed" row shows it).
  crocoddyl: a pinocchio model with one ``JointModelRUBY`` joint (q = (cos th, sin th),
  v = thd; a unit point mass 1 m below the axis), ``DifferentialActionModelFreeFwdDynamics``
  with ``ActuationModelFull``, integrated by ``IntegratedActionModelEuler`` (which is the
  same symplectic step: v' = v + a dt, q' = q (+) v' dt).
* **Cost** (``final_only`` track-state cost, angle error wrapped)::

      J = sum_{t=0}^{N-1} dt * wc/2 * u_t^2  +  1/2 * (wp * e_N^2 + wv * thd_N^2),
      e_N = wrap(th_N - pi),   wp = 100, wv = 10, wc = 0.01, dt = 0.01, N = 137

  crocoddyl: running ``ResidualModelControl`` with weight wc (crocoddyl's quadratic
  activation has the 1/2, the Euler integrator multiplies running costs by dt), terminal
  ``ResidualModelState`` to x* = (cos pi, sin pi, 0) with ``ActivationModelWeightedQuad``
  (wp, wv) (the RUBY state difference is the wrapped angle error).
* **Limits**: |u| <= U = 5 N m (gpslab ``control_limits="boxqp"``; crocoddyl the action
  models' ``u_lb``/``u_ub`` with ``SolverBoxFDDP``). No state limits.
* **Start**: x0 = (pi/2, 0) (crocoddyl q0 = (cos pi/2, sin pi/2)). **Initial controls**: all
  zero; both solvers start from the feasible rollout of the zero controls (crocoddyl:
  ``problem.rollout`` with ``is_feasible=True``). Each solver keeps its own default
  stopping rule; ``--max-iter`` caps both.

Timing: the timed region is solver construction + initial rollout + solve (the environment
and the shooting problem are built once, outside it). **Cold** is the first solve in the
process (for gpslab it includes numba JIT compilation and lazy imports); **warm** is the
median over ``--repeats`` later solves in the same process, run alternately gpslab /
crocoddyl so that machine noise hits both alike. crocoddyl runs single-threaded by default
(``--crocoddyl-threads``; its fastest setting for this 1-DOF problem).

Fair evaluation: both final control sequences are replayed from x0 by gpslab's one open-loop
rollout (:func:`gpslab.trajectory.open_loop_states`, the sampler's replay through the env's
transition) and scored by the same ``env.cost.total``. Verification (printed; wrong dynamics
raise before any solve, any failed check makes the exit status 1): crocoddyl's one-step
transition equals ``step_state`` on random states and controls (this catches the crocoddyl
3.2.1 + pin 4.1.0 wrong-dynamics bug), crocoddyl's own rollout of its controls equals the
gpslab replay to ~1e-9, and crocoddyl's cost of a trajectory equals ``env.cost.total`` on it
(running and terminal parts apart).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.trajectory import open_loop_states
from gpslab.validation import wrap_angle

__all__ = [
    "CrocoddylPendulum",
    "format_table",
    "main",
    "make_env",
    "profile_gpslab",
    "run_benchmark",
    "solve_crocoddyl",
    "solve_gpslab",
    "verify_crocoddyl",
]

ENV_ID = "gpslab/Pendulum-track-state-v0"
DEFAULT_HORIZON = 137
DEFAULT_MAX_TORQUE = 5.0
DEFAULT_REPEATS = 20
DEFAULT_MAX_ITER = 200
STATE_TOL = 1e-9  # replay agreement (rad, rad/s)
COST_RTOL = 1e-9  # relative cost agreement
COST_TARGET = 1.01  # gpslab's cost must be <= 1.01 x crocoddyl's


def make_env(horizon: int = DEFAULT_HORIZON, max_torque: float = DEFAULT_MAX_TORQUE):
    """Experiment 2's env: final-only track-state cost, start (pi/2, 0), goal (pi, 0)."""
    import gymnasium

    import gpslab  # noqa: F401  (registers the env ids)

    return gymnasium.make(ENV_ID, cost="final_only", horizon=horizon, max_torque=max_torque)


# ------------------------------------------------------------------------------ crocoddyl ----
class CrocoddylPendulum:
    """The pendulum swing-up as a crocoddyl ``ShootingProblem`` built from a gpslab env.

    The physics and cost parameters are read from the env (``env.unwrapped.physics`` and
    ``env.unwrapped.cost``), so both sides describe one problem. States convert between the
    gpslab form (th, thd) and crocoddyl's (cos th, sin th, thd) with :meth:`to_croc` /
    :meth:`from_croc`. ``nthreads`` is the shooting problem's OpenMP thread count.
    """

    def __init__(self, env, nthreads: int = 1):
        import crocoddyl
        import pinocchio

        self.crocoddyl = crocoddyl
        sim = env.unwrapped
        p, c = sim.physics, sim.cost
        if p.b != 0.0 or p.integrator != "semi_implicit":
            raise ValueError(f"the crocoddyl model assumes b = 0 and semi-implicit Euler, got "
                             f"b={p.b!r}, integrator={p.integrator!r}")
        if getattr(c, "mode", None) != "final_only":
            raise ValueError(f"the crocoddyl model has the final_only cost, got "
                             f"mode={getattr(c, 'mode', None)!r}")
        self.dt, self.horizon = float(p.dt), int(sim.horizon)
        self.max_torque = float(p.max_torque)

        model = pinocchio.Model()
        joint = model.addJoint(0, pinocchio.JointModelRUBY(), pinocchio.SE3.Identity(), "hinge")
        # point mass m at distance l below the axis: inertia m l^2 about the joint, and
        # gravity torque -m g l sin(th) with th = 0 hanging down (rotation about y, g along -z)
        model.appendBodyToJoint(
            joint, pinocchio.Inertia(p.m, np.array([0.0, 0.0, -p.l]), np.zeros((3, 3))),
            pinocchio.SE3.Identity())
        model.gravity.linear = np.array([0.0, 0.0, -p.g])
        self.pin_model = model
        self.state = crocoddyl.StateMultibody(model)
        actuation = crocoddyl.ActuationModelFull(self.state)

        goal = self.to_croc(sim.goal)

        def differential(terminal: bool):
            costs = crocoddyl.CostModelSum(self.state, 1)
            if terminal:
                act = crocoddyl.ActivationModelWeightedQuad(np.array([c.wp, c.wv], dtype=float))
                res = crocoddyl.ResidualModelState(self.state, goal, 1)
                costs.addCost("goal", crocoddyl.CostModelResidual(self.state, act, res), 1.0)
            else:
                res = crocoddyl.ResidualModelControl(self.state, 1)
                costs.addCost("control", crocoddyl.CostModelResidual(self.state, res), c.wc)
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(self.state, actuation, costs)
            dam.u_lb = np.array([-self.max_torque])
            dam.u_ub = np.array([self.max_torque])
            return dam

        self.running_model = crocoddyl.IntegratedActionModelEuler(differential(False), self.dt)
        self.terminal_model = crocoddyl.IntegratedActionModelEuler(differential(True), 0.0)
        self.x0 = self.to_croc(sim.start)
        self.problem = crocoddyl.ShootingProblem(
            self.x0, [self.running_model] * self.horizon, self.terminal_model)
        # One thread by default: with 1-DOF nodes, crocoddyl's OpenMP split over nodes costs
        # more than it saves, and on a shared 2-core machine it turns spin-waits into
        # 5-10x slowdowns. ``--crocoddyl-threads`` sets it.
        self.problem.nthreads = int(nthreads)

    @staticmethod
    def to_croc(x) -> np.ndarray:
        """(..., 2) gpslab states (th, thd) -> (..., 3) crocoddyl states (cos, sin, thd)."""
        x = np.asarray(x, dtype=float)
        return np.stack([np.cos(x[..., 0]), np.sin(x[..., 0]), x[..., 1]], axis=-1)

    @staticmethod
    def from_croc(xc) -> np.ndarray:
        """(..., 3) crocoddyl states -> (..., 2) gpslab states, angle in [-pi, pi]."""
        xc = np.asarray(xc, dtype=float)
        return np.stack([np.arctan2(xc[..., 1], xc[..., 0]), xc[..., 2]], axis=-1)

    def step(self, x, u) -> np.ndarray:
        """One running-model transition of gpslab states: x (B, 2), u (B, 1) -> x' (B, 2)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.asarray(u, dtype=float).reshape(-1, 1)
        data = self.running_model.createData()
        out = np.empty_like(x)
        for i in range(x.shape[0]):
            self.running_model.calc(data, self.to_croc(x[i]), u[i])
            out[i] = self.from_croc(np.array(data.xnext))
        return out

    def acceleration(self, x, u) -> np.ndarray:
        """Joint acceleration (rad/s^2) from the differential model: x (B, 2), u (B, 1) -> (B,)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.asarray(u, dtype=float).reshape(-1, 1)
        dam = self.running_model.differential
        data = dam.createData()
        acc = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            dam.calc(data, self.to_croc(x[i]), u[i])
            acc[i] = float(np.asarray(data.xout)[0])
        return acc

    def rollout(self, us) -> np.ndarray:
        """crocoddyl's own rollout of controls (N, 1) from x0, as gpslab states (N+1, 2)."""
        us = [np.asarray(u, dtype=float).reshape(1) for u in np.asarray(us).reshape(-1, 1)]
        return self.from_croc(np.array(self.problem.rollout(us)))

    def cost_terms(self, x, us) -> tuple[float, float]:
        """crocoddyl's (running, terminal) cost of gpslab states (N+1, 2) and controls (N, 1)."""
        xs = [xc for xc in self.to_croc(np.asarray(x, dtype=float))]
        us = [np.asarray(u, dtype=float).reshape(1) for u in np.asarray(us).reshape(-1, 1)]
        self.problem.calc(xs, us)
        running = float(sum(d.cost for d in self.problem.runningDatas))
        return running, float(self.problem.terminalData.cost)


def solve_crocoddyl(croc: CrocoddylPendulum, max_iter: int = DEFAULT_MAX_ITER) -> dict[str, Any]:
    """Box-FDDP from zero controls (feasible rollout). Returns us (N, 1), cost, iterations, time."""
    crocoddyl = croc.crocoddyl
    t0 = time.perf_counter()
    solver = crocoddyl.SolverBoxFDDP(croc.problem)
    us0 = [np.zeros(1) for _ in range(croc.horizon)]
    xs0 = croc.problem.rollout(us0)
    converged = solver.solve(xs0, us0, max_iter, True)
    wall = time.perf_counter() - t0
    return {
        "us": np.array(solver.us).reshape(-1, 1),
        "own_cost": float(solver.cost),
        "iterations": int(solver.iter),
        "converged": bool(converged),
        "time_s": wall,
    }


# --------------------------------------------------------------------------------- gpslab ----
def _ilqr_class():
    from gpslab.algos import ILQR

    return ILQR


def solve_gpslab(env, max_iter: int = DEFAULT_MAX_ITER) -> dict[str, Any]:
    """gpslab ILQR (box-QP limits) from zero controls. Returns us (N, 1), cost, iterations, time.

    The options are :class:`gpslab.algos.ILQRSettings` fields; the rest keep their defaults.
    """
    ILQR = _ilqr_class()
    t0 = time.perf_counter()
    algo = ILQR(env, horizon=env.unwrapped.horizon, init="zeros", max_iter=max_iter,
                control_limits="boxqp", verbose=0)
    algo.learn()
    wall = time.perf_counter() - t0
    return {
        "us": np.asarray(algo.u_bar, dtype=float).reshape(-1, 1),
        "own_cost": float(algo.cost),
        "iterations": int(algo.n_iter),
        "converged": bool(algo.converged),
        "time_s": wall,
    }


# --------------------------------------------------------------------------- verification ----
def verify_crocoddyl(env, croc: CrocoddylPendulum, us_solution=None, *, n_points: int = 64,
                     seed: int = 0, dynamics_only: bool = False) -> dict[str, float]:
    """Check that crocoddyl's problem is gpslab's problem. Returns the measured discrepancies.

    With ``dynamics_only`` only the first two (the run's pre-check: it touches none of
    gpslab's compiled rollouts, so gpslab's cold solve still pays for loading them).

    * ``step_max_err``: one-step transition, crocoddyl vs ``step_state``, on ``n_points``
      random states (|thd| <= 5) and controls within the limits (angle error wrapped).
    * ``accel_max_err``: the differential model's acceleration vs u - m g l sin(th) / (m l^2).
    * ``rollout_max_err``: crocoddyl's rollout of ``us_solution`` (default: random controls)
      vs the gpslab replay.
    * ``cost_rel_err`` (+ running/terminal parts): crocoddyl's cost vs ``env.cost.total`` on
      the gpslab replay of random controls, and ``solution_cost_rel_err`` on ``us_solution``.
    """
    sim = env.unwrapped
    p = sim.physics
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(-np.pi, np.pi, n_points), rng.uniform(-5.0, 5.0, n_points)], 1)
    u = rng.uniform(-p.max_torque, p.max_torque, (n_points, 1))
    ref = sim.step_state(x, u)
    got = croc.step(x, u)
    step_err = np.abs(np.stack([wrap_angle(got[:, 0] - ref[:, 0]), got[:, 1] - ref[:, 1]], 1))
    acc_ref = (u[:, 0] - p.m * p.g * p.l * np.sin(x[:, 0])) / p.inertia
    acc_err = np.abs(croc.acceleration(x, u) - acc_ref)

    us_rand = rng.uniform(-p.max_torque, p.max_torque, (croc.horizon, 1))
    out: dict[str, float] = {
        "step_max_err": float(step_err.max()),
        "accel_max_err": float(acc_err.max()),
    }
    if dynamics_only:
        return out
    us_roll = us_rand if us_solution is None else np.asarray(us_solution).reshape(-1, 1)
    xg, xc = open_loop_states(sim, sim.start, us_roll), croc.rollout(us_roll)
    out["rollout_max_err"] = float(max(np.abs(wrap_angle(xg[:, 0] - xc[:, 0])).max(),
                                       np.abs(xg[:, 1] - xc[:, 1]).max()))
    out["rollout_max_speed"] = float(np.abs(xg[:, 1]).max())

    def cost_check(us, prefix):
        xs = open_loop_states(sim, sim.start, us)
        run_g = float(sim.cost.running(xs[:-1], us, np.arange(us.shape[0])).sum())
        term_g = float(sim.cost.terminal(xs[-1:])[0])
        total_g = float(sim.cost.total(xs, us))
        run_c, term_c = croc.cost_terms(xs, us)
        out[f"{prefix}gpslab_cost"] = total_g
        out[f"{prefix}crocoddyl_cost"] = run_c + term_c
        out[f"{prefix}cost_rel_err"] = abs(run_c + term_c - total_g) / max(abs(total_g), 1e-300)
        out[f"{prefix}running_rel_err"] = abs(run_c - run_g) / max(abs(run_g), 1e-300)
        out[f"{prefix}terminal_rel_err"] = abs(term_c - term_g) / max(abs(term_g), 1e-300)

    cost_check(us_rand, "")
    if us_solution is not None:
        cost_check(np.asarray(us_solution).reshape(-1, 1), "solution_")
    return out


def check_verification(v: dict[str, float]) -> list[str]:
    """Names of the failed checks in a :func:`verify_crocoddyl` result (empty when all pass)."""
    failed = [k for k in ("step_max_err", "accel_max_err", "rollout_max_err") if v[k] > STATE_TOL]
    failed += [k for k, val in v.items() if k.endswith("rel_err") and val > COST_RTOL]
    return failed


# ------------------------------------------------------------------------------ benchmark ----
def _evaluate(env, us) -> dict[str, float]:
    sim = env.unwrapped
    xs = open_loop_states(sim, sim.start, us)
    e = wrap_angle(xs[-1, 0] - sim.goal[0])
    return {
        "cost": float(sim.cost.total(xs, us)),
        "final_angle_err": float(e),
        "final_speed": float(xs[-1, 1] - sim.goal[1]),
        "max_abs_speed": float(np.abs(xs[:, 1]).max()),
        "max_abs_u": float(np.abs(us).max()),
    }


def run_benchmark(*, repeats: int = DEFAULT_REPEATS, horizon: int = DEFAULT_HORIZON,
                  max_torque: float = DEFAULT_MAX_TORQUE, max_iter: int = DEFAULT_MAX_ITER,
                  crocoddyl_threads: int = 1, include_gpslab: bool = True) -> dict[str, Any]:
    """Solve the problem with both solvers; return results, timings and verification.

    ``repeats`` warm solves per solver follow one cold solve each. With
    ``include_gpslab=False`` (or when ``gpslab.algos.ILQR`` cannot be imported) only the
    crocoddyl side runs and ``results["gpslab"]`` is ``None`` with the reason in
    ``results["gpslab_error"]``.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats!r}")
    env = make_env(horizon, max_torque)
    croc = CrocoddylPendulum(env, nthreads=crocoddyl_threads)

    # Dynamics first: with wrong dynamics (crocoddyl 3.2.1 + pin 4.1.0) nothing below means
    # anything.
    pre = verify_crocoddyl(env, croc, dynamics_only=True)
    bad = [k for k in ("step_max_err", "accel_max_err") if pre[k] > STATE_TOL]
    if bad:
        raise RuntimeError(f"crocoddyl's pendulum dynamics disagree with gpslab's ({bad}: "
                           f"{ {k: pre[k] for k in bad} }); check the pin/crocoddyl versions "
                           "(crocoddyl 3.2.1 needs pin==4.0.0)")

    gp_error = None
    if include_gpslab:
        try:
            _ilqr_class()
        except ImportError as exc:
            gp_error = f"gpslab.algos.ILQR not importable: {exc}"
    else:
        gp_error = "skipped (include_gpslab=False)"
    run_gp = gp_error is None

    sides = ["gpslab", "crocoddyl"] if run_gp else ["crocoddyl"]
    solve = {"gpslab": lambda: solve_gpslab(env, max_iter),
             "crocoddyl": lambda: solve_crocoddyl(croc, max_iter)}
    cold = {s: solve[s]() for s in sides}
    warm: dict[str, list[dict[str, Any]]] = {s: [] for s in sides}
    for _ in range(repeats):
        for s in sides:
            warm[s].append(solve[s]())

    results: dict[str, Any] = {"gpslab": None, "gpslab_error": gp_error}
    for s in sides:
        last = warm[s][-1]
        times = [r["time_s"] for r in warm[s]]
        med = statistics.median(times)
        results[s] = {
            **_evaluate(env, last["us"]),
            "own_cost": last["own_cost"],
            "iterations": last["iterations"],
            "converged": last["converged"],
            "cold_s": cold[s]["time_s"],
            "warm_median_s": med,
            "warm_min_s": min(times),
            "warm_max_s": max(times),
            "per_iter_s": med / max(last["iterations"], 1),
            "deterministic": all(np.array_equal(r["us"], last["us"]) for r in warm[s]),
            "us": last["us"][:, 0].tolist(),
        }

    verification = verify_crocoddyl(env, croc, np.asarray(results["crocoddyl"]["us"])[:, None])
    results["verification"] = verification
    results["verification_failed"] = check_verification(verification)
    if run_gp:
        g, c = results["gpslab"], results["crocoddyl"]
        results["cost_ratio"] = g["cost"] / c["cost"]
        results["time_ratio"] = g["warm_median_s"] / c["warm_median_s"]
        results["time_ratio_min"] = g["warm_min_s"] / c["warm_min_s"]
        results["cost_target_met"] = g["cost"] <= COST_TARGET * c["cost"]
        results["speed_target_met"] = g["warm_median_s"] <= c["warm_median_s"]
        results["stretch_target_met"] = 3.0 * g["warm_median_s"] <= c["warm_median_s"]
    results["settings"] = {"repeats": repeats, "horizon": horizon, "max_torque": max_torque,
                           "max_iter": max_iter, "crocoddyl_threads": crocoddyl_threads,
                           "env_id": ENV_ID}
    results["machine"] = {**_machine_info(), "crocoddyl_nthreads": int(croc.problem.nthreads)}
    return results


def _machine_info() -> dict[str, Any]:
    info: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        info["cpu"] = platform.processor()
    import os

    info["cpus"] = os.cpu_count()
    for mod in ("numpy", "numba", "crocoddyl", "pinocchio"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001  (version report only)
            info[mod] = None
    return info


# ---------------------------------------------------------------------------------- output ----
def _ms(s: float) -> str:
    return f"{1e3 * s:.2f}"


def format_table(results: dict[str, Any]) -> str:
    """A Markdown table of the results (pasteable into the README) and the check lines."""
    sides = [s for s in ("gpslab", "crocoddyl") if results.get(s)]
    names = {"gpslab": "gpslab ILQR (boxqp)", "crocoddyl": "crocoddyl Box-FDDP"}
    rows = [
        ("final cost J (gpslab replay)", lambda r: f"{r['cost']:.6f}"),
        ("solver's own cost", lambda r: f"{r['own_cost']:.6f}"),
        ("iterations", lambda r: f"{r['iterations']}"),
        ("converged", lambda r: "yes" if r["converged"] else "no"),
        ("cold solve (ms)", lambda r: _ms(r["cold_s"])),
        ("warm solve, median (ms)", lambda r: _ms(r["warm_median_s"])),
        ("warm solve, min-max (ms)", lambda r: f"{_ms(r['warm_min_s'])}-{_ms(r['warm_max_s'])}"),
        ("time / iteration (ms)", lambda r: f"{1e3 * r['per_iter_s']:.3f}"),
        ("final angle error (rad)", lambda r: f"{r['final_angle_err']:+.4f}"),
        ("final velocity (rad/s)", lambda r: f"{r['final_speed']:+.4f}"),
        ("peak speed (rad/s)", lambda r: f"{r['max_abs_speed']:.3f}"),
    ]
    lines = ["| | " + " | ".join(names[s] for s in sides) + " |",
             "|---|" + "---:|" * len(sides)]
    for label, fmt in rows:
        lines.append(f"| {label} | " + " | ".join(fmt(results[s]) for s in sides) + " |")
    st = results["settings"]
    m = results["machine"]
    out = ["", f"Pendulum swing-up, N = {st['horizon']}, |u| <= {st['max_torque']:g}, "
           f"warm = median of {st['repeats']} solves; {m.get('cpu')} ({m.get('cpus')} CPUs), "
           f"crocoddyl {m.get('crocoddyl')} ({m.get('crocoddyl_nthreads')} threads), "
           f"pinocchio {m.get('pinocchio')}, numba {m.get('numba')}", "", *lines, ""]
    if "time_ratio" in results:
        c = results["crocoddyl"]["cost"]
        out += [
            f"gpslab / crocoddyl: cost ratio {results['cost_ratio']:.4f}, warm time ratio "
            f"{results['time_ratio']:.3f} of medians ({results['time_ratio_min']:.3f} of minima); "
            f"gpslab speed-up {1 / results['time_ratio']:.2f}x",
            f"cost target  (gpslab <= crocoddyl + 1% = {COST_TARGET * c:.6f}): "
            f"{'MET' if results['cost_target_met'] else 'NOT MET'}",
            f"speed target (gpslab warm <= crocoddyl warm): "
            f"{'MET' if results['speed_target_met'] else 'NOT MET'}; stretch (3x faster): "
            f"{'MET' if results['stretch_target_met'] else 'NOT MET'}",
        ]
    else:
        out.append(f"gpslab side not run: {results.get('gpslab_error')}")
    v = results["verification"]
    out += [
        "",
        "Verification (crocoddyl problem == gpslab problem):",
        "  one-step transition vs env.step_state, 64 random (x, u): "
        f"max err {v['step_max_err']:.2e}",
        "  crocoddyl acceleration vs u - m g l sin(th), same points: "
        f"max err {v['accel_max_err']:.2e}",
        "  crocoddyl rollout vs gpslab replay of Box-FDDP controls: "
        f"max err {v['rollout_max_err']:.2e}",
        f"  cost, random controls:  crocoddyl {v['crocoddyl_cost']:.12f}  gpslab "
        f"{v['gpslab_cost']:.12f}  (rel err {v['cost_rel_err']:.1e}; running "
        f"{v['running_rel_err']:.1e}, terminal {v['terminal_rel_err']:.1e})",
        f"  cost, Box-FDDP solution: crocoddyl {v['solution_crocoddyl_cost']:.12f}  gpslab "
        f"{v['solution_gpslab_cost']:.12f}  (rel err {v['solution_cost_rel_err']:.1e})",
        "  all checks passed" if not results["verification_failed"]
        else f"  FAILED: {results['verification_failed']}",
    ]
    return "\n".join(out)


def profile_gpslab(horizon: int = DEFAULT_HORIZON, max_torque: float = DEFAULT_MAX_TORQUE,
                   max_iter: int = DEFAULT_MAX_ITER, top: int = 25) -> str:
    """cProfile report (top ``top`` by cumulative time) of one warm gpslab solve."""
    import cProfile
    import io
    import pstats

    env = make_env(horizon, max_torque)
    solve_gpslab(env, max_iter)  # cold: JIT and imports out of the way
    prof = cProfile.Profile()
    prof.enable()
    res = solve_gpslab(env, max_iter)
    prof.disable()
    buf = io.StringIO()
    buf.write(f"cProfile of one warm gpslab solve ({1e3 * res['time_s']:.2f} ms under the "
              f"profiler, {res['iterations']} iterations):\n")
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(top)
    return buf.getvalue()


def _sweep(args) -> int:
    """``--horizons``: the benchmark at each horizon, one table row each."""
    rows, failed, out = [], False, {}
    for N in args.horizons:
        r = run_benchmark(repeats=args.repeats, horizon=N, max_torque=args.max_torque,
                          max_iter=args.max_iter, crocoddyl_threads=args.crocoddyl_threads)
        g, c = r["gpslab"], r["crocoddyl"]
        failed |= bool(r["verification_failed"])
        out[N] = {k: r[k] for k in ("cost_ratio", "time_ratio")} | {
            "gpslab_ms": 1e3 * g["warm_median_s"], "crocoddyl_ms": 1e3 * c["warm_median_s"]}
        rows.append(f"| {N} | {g['cost']:.6f} | {c['cost']:.6f} | {g['iterations']} | "
                    f"{c['iterations']} | {1e3 * g['warm_median_s']:.2f} | "
                    f"{1e3 * c['warm_median_s']:.2f} | {1 / r['time_ratio']:.2f}x |")
    print(f"\nhorizon sweep, median of {args.repeats} warm solves each\n")
    print("| N | gpslab J | crocoddyl J | gpslab it. | crocoddyl it. | gpslab ms | crocoddyl ms "
          "| speed-up |\n|---:|---:|---:|---:|---:|---:|---:|---:|")
    print("\n".join(rows))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, default=float))
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (1 when a verification check fails)."""
    parser = argparse.ArgumentParser(
        prog="python -m gpslab.scripts.bench_ilqr",
        description="gpslab ILQR vs crocoddyl Box-FDDP on the pendulum swing-up (experiment 2).")
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS,
                        help=f"warm solves per solver (median reported), default {DEFAULT_REPEATS}")
    parser.add_argument("--horizon", type=int, default=DEFAULT_HORIZON,
                        help=f"number of steps N, default {DEFAULT_HORIZON}")
    parser.add_argument("--max-torque", type=float, default=DEFAULT_MAX_TORQUE,
                        help=f"torque limit |u| <= U (N m), default {DEFAULT_MAX_TORQUE:g}")
    parser.add_argument("--max-iter", type=int, default=DEFAULT_MAX_ITER,
                        help=f"iteration cap for both solvers, default {DEFAULT_MAX_ITER}")
    parser.add_argument("--crocoddyl-threads", type=int, default=1,
                        help="OpenMP threads of crocoddyl's shooting problem, default 1")
    parser.add_argument("--profile", type=int, default=0, metavar="K",
                        help="after the benchmark, cProfile one warm gpslab solve and print "
                             "its top K functions by cumulative time")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH",
                        help="also write the results (incl. both control sequences) as JSON")
    parser.add_argument("--horizons", type=int, nargs="+", default=None, metavar="N",
                        help="the sweep mode: one benchmark per horizon (e.g. 78 100 137 180 "
                             "240), a table of both solvers' costs and warm times per horizon")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.horizon < 1:
        parser.error(f"--horizon must be >= 1, got {args.horizon}")
    if args.crocoddyl_threads < 1:
        parser.error(f"--crocoddyl-threads must be >= 1, got {args.crocoddyl_threads}")
    if not args.max_torque > 0:
        parser.error(f"--max-torque must be > 0, got {args.max_torque}")

    if args.horizons:
        return _sweep(args)
    results = run_benchmark(repeats=args.repeats, horizon=args.horizon,
                            max_torque=args.max_torque, max_iter=args.max_iter,
                            crocoddyl_threads=args.crocoddyl_threads)
    print(format_table(results))
    if args.profile > 0 and results["gpslab"] is not None:
        print("\n" + profile_gpslab(args.horizon, args.max_torque, args.max_iter, args.profile))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2, default=float))
        print(f"\nresults written to {args.json}")
    return 1 if results["verification_failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
