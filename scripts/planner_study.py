"""iLQR initialised by kinodynamic planners on the pendulum swing-up (thesis 3.5.3).

Start (pi/2, 0), goal (pi, 0), |u| <= 5 N m, the time-varying cost of 3.5.3
(``cost="time_varying"``, ``(t/N)^2`` intermediate weights). Two studies:

* **three cases** (figures 3.11-3.16): iLQR from three planner outputs, chosen to show a plan
  that iLQR improves a lot, one it barely changes (already near a local optimum) and one too
  poor for iLQR to reach the goal; for each a phase plot and a control plot of initial vs
  optimised, and a table of initial cost, final cost and final state error;
* **sweep**: for each of 20 seeds, iLQR from the RRT plan, from the SST plan, and from zero
  controls at each plan's horizon; success rates.

The planner chooses the horizon N (the point of 3.5.3); iLQR then runs with N = plan length,
on an env made with ``horizon=N`` so the cost's ``(t/N)^2`` weights refer to that N.

Reproduce (about 4 minutes on 2 cores)::

    python -m gpslab.scripts.planner_study --out docs/figures/planners

Writes ``cases.csv``, ``sweep.csv``, ``summary.csv`` and ``case{1,2,3}_{phase,control}.png``.
"""

from __future__ import annotations

import argparse
import csv
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CASES", "SUCCESS_TOL", "run_initialisation_study", "run_one", "main"]

ENV_ID = "gpslab/Pendulum-track-state-v0"
ENV_KWARGS = dict(cost="time_varying", max_torque=5.0)
START = (np.pi / 2, 0.0)
GOAL = (np.pi, 0.0)

#: success: final |wrapped angle error| < 0.1 rad and |velocity error| < 0.5 rad/s
SUCCESS_TOL = (0.1, 0.5)

#: The three cases. Found by running iLQR from the plans of seeds 0-9 (rrt at tolerance 0.1,
#: 0.05 and 1.0; sst at 0.05) and taking the largest relative cost drop, the smallest change,
#: and a plan whose loose goal region lets the planner stop at a horizon below the 137-step
#: minimum swing-up time, so iLQR cannot reach the goal in it.
CASES: tuple[dict[str, Any], ...] = (
    dict(name="case1", label="iLQR improves the plan a lot", planner="rrt", seed=0,
         goal_tolerance=0.1),
    dict(name="case2", label="plan already near a local optimum", planner="sst", seed=7,
         goal_tolerance=0.05),
    dict(name="case3", label="initialisation too poor: goal not reached", planner="rrt",
         seed=4, goal_tolerance=1.0),
)


def _make_env(horizon: int):
    import gymnasium

    import gpslab  # noqa: F401

    return gymnasium.make(ENV_ID, horizon=int(horizon), **ENV_KWARGS)


def _errors(sim, x_final) -> tuple[float, float]:
    e = sim.state_difference(np.asarray(x_final, dtype=float), np.asarray(GOAL))
    return float(e[0]), float(e[1])


def _success(err: tuple[float, float]) -> bool:
    return abs(err[0]) < SUCCESS_TOL[0] and abs(err[1]) < SUCCESS_TOL[1]


def run_one(init: str, *, seed: int = 0, horizon: int | None = None,
            plan_kwargs: dict[str, Any] | None = None, ilqr_kwargs: dict[str, Any] | None = None
            ) -> dict[str, Any]:
    """Plan (for ``init`` "rrt"/"sst") or take zero controls, then run iLQR; return a row.

    ``horizon`` is needed for ``init="zeros"``; planners choose their own. The row has
    ``init``, ``seed``, ``N``, ``planned`` (planner solved), ``plan_time_s``, ``J_init``,
    ``J_final``, ``err_theta``/``err_theta_dot`` (final wrapped error, rad and rad/s),
    ``success`` and, under ``_traj``, the arrays (initial and optimised x, u) for plots.
    """
    from gpslab.algos import ILQR
    from gpslab.algos.planners import DEFAULTS, PlanningError, plan

    plan_kwargs = dict(plan_kwargs or {})
    row: dict[str, Any] = dict(init=init, seed=int(seed))
    if init in ("rrt", "sst"):
        row["goal_tolerance"] = plan_kwargs.get("goal_tolerance", DEFAULTS["goal_tolerance"])
    t0 = time.perf_counter()
    if init in ("rrt", "sst"):
        try:
            traj = plan(_make_env(240), init, seed=seed, start=START, goal=GOAL, **plan_kwargs)
        except PlanningError:
            row.update(planned=False, plan_time_s=time.perf_counter() - t0, N=None, J_init=None,
                       J_final=None, err_theta=None, err_theta_dot=None, success=False)
            return row
        N, init_arg = traj.horizon, traj
        row.update(planned=True, plan_iterations=traj.info["iterations"],
                   plan_goal_distance=traj.info["goal_distance"])
    elif init == "zeros":
        if horizon is None:
            raise ValueError("init='zeros' needs a horizon")
        N, init_arg = int(horizon), "zeros"
        row.update(planned=None)
    else:
        raise ValueError(f"init must be 'rrt', 'sst' or 'zeros', got {init!r}")
    row["plan_time_s"] = time.perf_counter() - t0
    env = _make_env(N)
    model = ILQR(env, horizon=N, init=init_arg, x0=np.asarray(START), **(ilqr_kwargs or {}))
    model.learn()
    err0 = _errors(env.unwrapped, model.x_init[-1])
    err = _errors(env.unwrapped, model.x_bar[-1])
    dx = np.abs(env.unwrapped.state_difference(model.x_bar, model.x_init)).max(axis=0)
    row.update(N=N, J_init=float(model.cost_init), J_final=float(model.cost),
               err0_theta=err0[0], err0_theta_dot=err0[1], err_theta=err[0], err_theta_dot=err[1],
               max_dtheta=float(dx[0]), max_dtheta_dot=float(dx[1]), ilqr_iters=model.n_iter,
               stop_reason=model.stop_reason, success=_success(err))
    row["_traj"] = dict(x_init=model.x_init, u_init=model.u_init, x=model.x_bar, u=model.u_bar,
                        dt=env.unwrapped.dt, limits=(env.unwrapped.action_low,
                                                     env.unwrapped.action_high))
    return row


def _sweep_seed(seed: int, plan_kwargs: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for planner in ("rrt", "sst"):
        r = run_one(planner, seed=seed, plan_kwargs=plan_kwargs)
        rows.append(r)
        if r["N"] is not None:
            z = run_one("zeros", seed=seed, horizon=r["N"])
            z["init"] = f"zeros@N_{planner}"
            rows.append(z)
    for r in rows:
        r.pop("_traj", None)
    return rows


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys and not k.startswith("_")]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()
                        if not k.startswith("_")})
    return path


def _summary(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for init in ("rrt", "sst", "zeros@N_rrt", "zeros@N_sst"):
        rs = [r for r in rows if r["init"] == init]
        if not rs:
            continue
        done = [r for r in rs if r["N"] is not None]
        out.append(dict(
            init=init, runs=len(rs), planned=sum(bool(r.get("planned", True)) for r in rs),
            successes=sum(bool(r["success"]) for r in rs),
            success_rate=sum(bool(r["success"]) for r in rs) / len(rs),
            median_N=float(np.median([r["N"] for r in done])) if done else None,
            median_J_final=float(np.median([r["J_final"] for r in done])) if done else None,
            median_plan_time_s=float(np.median([r["plan_time_s"] for r in rs]))))
    return out


def run_initialisation_study(out_dir: str | Path = "docs/figures/planners", *,
                             cases: Iterable[dict[str, Any]] = CASES,
                             seeds: Iterable[int] = range(20),
                             plan_kwargs: dict[str, Any] | None = None, n_jobs: int = 1,
                             plots: bool = True) -> dict[str, Any]:
    """Run the three cases and the seed sweep; write CSVs and figures to ``out_dir``.

    Parameters
    ----------
    out_dir : folder for ``cases.csv``, ``sweep.csv``, ``summary.csv`` and the PNGs.
    cases : dicts with ``name``, ``label``, ``planner``, ``seed`` and any :func:`plan` kwargs.
    seeds : sweep seeds (default 0..19); each runs RRT, SST and zeros at both horizons.
    plan_kwargs : extra :func:`plan` kwargs for the sweep (default: the planner defaults).
    n_jobs : worker processes for the sweep (results do not depend on it).
    plots : write the phase/control plots of the cases.

    Returns
    -------
    dict with ``cases`` (rows), ``sweep`` (rows), ``summary`` (success rates per init),
    ``figures`` (paths) and ``files`` (CSV paths).
    """
    from gpslab.plots import control_plot, phase_plot

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    case_rows, figures = [], []
    for case in cases:
        case = dict(case)
        name, label = case.pop("name"), case.pop("label", "")
        planner, seed = case.pop("planner"), case.pop("seed")
        row = run_one(planner, seed=seed, plan_kwargs=case)
        row = dict(case=name, label=label, **row)
        case_rows.append(row)
        tr = row.get("_traj")
        if plots and tr is not None:
            title = (f"{name}: {planner.upper()} seed {seed}, tol {case.get('goal_tolerance')}, "
                     f"N = {row['N']}")
            figures.append(phase_plot(tr["x"], tr["x_init"], start=START, goal=GOAL,
                                      path=out / f"{name}_phase.png", title=title,
                                      init_label=f"{planner.upper()} plan", label="iLQR"))
            figures.append(control_plot(tr["u"], tr["u_init"], dt=tr["dt"], limits=tr["limits"],
                                        path=out / f"{name}_control.png", title=title,
                                        init_label=f"{planner.upper()} plan", label="iLQR"))
    seeds = list(seeds)
    pk = dict(plan_kwargs or {})
    if n_jobs > 1:
        with ProcessPoolExecutor(n_jobs) as pool:
            chunks = list(pool.map(_sweep_seed, seeds, [pk] * len(seeds)))
    else:
        chunks = [_sweep_seed(s, pk) for s in seeds]
    sweep = [r for c in chunks for r in c]
    summary = _summary(sweep)
    files = [_write_csv(out / "cases.csv", case_rows), _write_csv(out / "sweep.csv", sweep),
             _write_csv(out / "summary.csv", summary)]
    for r in case_rows:
        r.pop("_traj", None)
    return dict(cases=case_rows, sweep=sweep, summary=summary, figures=figures, files=files)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Command line: ``python -m gpslab.scripts.planner_study [--out DIR] [--seeds 20]``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/figures/planners")
    ap.add_argument("--seeds", type=int, default=20, help="sweep seeds 0..SEEDS-1")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run_initialisation_study(args.out, seeds=range(args.seeds), n_jobs=args.jobs)
    for r in res["cases"]:
        print(f"{r['case']}: {r['init']} seed {r['seed']} N={r['N']} J_init={r['J_init']:.3f} "
              f"J_final={r['J_final']:.3f} err=({r['err_theta']:+.3f}, {r['err_theta_dot']:+.3f}) "
              f"success={r['success']}")
    for s in res["summary"]:
        print(f"{s['init']:>12}: {s['successes']}/{s['runs']} successes")
    print(f"done in {time.perf_counter() - t0:.0f} s; files in {args.out}")
    return res


if __name__ == "__main__":
    main()
