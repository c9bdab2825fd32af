"""Statistics of the GPS-vs-direct-policy-search comparison, after ``rliable`` (Agarwal et al.
2021, "Deep RL at the edge of the statistical precipice"): the interquartile mean (IQM) of the
final scores with 95 % bootstrap confidence intervals over runs, rliable's performance
profiles, the env steps to reach a threshold with bootstrap intervals, and the learning curves
of every method as IQM across seeds with shaded 95 % intervals.

A *score matrix* is (runs, tasks): one row per seed, one column per scored unit of the task
(SUPERball: each belt face, so 3 seeds give 18 scores; the pendulum tasks: one column).
``rliable`` is an optional dependency (the ``compare`` extra); these functions import it when
called and say how to install it when it is missing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["curve_band", "interval_estimates", "markdown", "plot_curves", "plot_profiles",
           "steps_to"]


def _rliable():
    try:
        import warnings

        with warnings.catch_warnings():  # arch/optuna import-time deprecations
            warnings.simplefilter("ignore")
            from rliable import library, metrics
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("the comparison's statistics need rliable: pip install "
                          "'gpslab[compare]'") from exc
    return library, metrics


def interval_estimates(scores: dict[str, np.ndarray], *, reps: int = 2000,
                       seed: int = 0) -> dict[str, dict[str, float]]:
    """Per method: the IQM (rliable's ``aggregate_iqm``) and the median of all scores of its
    (runs, tasks) matrix, each with a 95 % percentile-bootstrap interval over *runs*: a
    resample draws whole rows (seeded, ``reps`` times). Whole rows, not rliable's stratified
    bootstrap (which resamples each column's runs on their own): SUPERball's columns are the
    belt faces of one network, correlated, so resampling them apart would treat 3 seeds as 18
    independent samples and narrow the interval; the runs are the samples."""
    _, metrics = _rliable()
    scores = {k: np.asarray(v, dtype=float).reshape(len(v), -1) for k, v in scores.items()
              if len(v)}
    out = {}
    for i, (k, x) in enumerate(scores.items()):
        if not np.isfinite(x).all():
            raise ValueError(f"scores of {k!r} hold NaN or inf")
        rng = np.random.default_rng([seed, i])
        idx = rng.integers(0, len(x), size=(reps, len(x)))
        iqm = np.array([metrics.aggregate_iqm(x[j]) for j in idx])
        med = np.median(x[idx].reshape(reps, -1), axis=1)
        (il, ih), (ml, mh) = np.percentile(iqm, [2.5, 97.5]), np.percentile(med, [2.5, 97.5])
        out[k] = {"iqm": float(metrics.aggregate_iqm(x)), "iqm_low": float(il),
                  "iqm_high": float(ih), "median": float(np.median(x)),
                  "median_low": float(ml), "median_high": float(mh),
                  "runs": int(x.shape[0]), "scores": int(x.size)}
    return out


def steps_to(curves: list[list[dict[str, float]]], metric: str, threshold: float, *,
             reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Env steps at which each run's learning curve first reaches ``threshold`` (``None``:
    not reached within its curve). A run that did not reach it counts as never (infinite
    steps): the median over all runs is reported only when more than half reached it, with a
    95 % percentile-bootstrap interval over runs (its upper end infinite, ``None``, when
    resamples of mostly unsuccessful runs put the median there)."""
    hits = []
    for rows in curves:
        hits.append(next((float(r["transitions"]) for r in rows
                          if r.get(metric, -np.inf) >= threshold), None))
    steps = np.array([np.inf if h is None else h for h in hits])
    reached = int(np.isfinite(steps).sum())
    out: dict[str, Any] = {"threshold": threshold, "runs": len(hits), "reached": reached,
                           "steps": hits, "budget": max((max((r["transitions"] for r in rows),
                                                             default=0) for rows in curves),
                                                        default=0)}
    if reached * 2 > len(hits):
        out["median"] = float(np.quantile(steps, 0.5, method="higher"))
        if len(hits) > 1:
            rng = np.random.default_rng(seed)
            meds = np.quantile(rng.choice(steps, size=(reps, steps.size)), 0.5, axis=1,
                               method="higher")
            lo, hi = np.quantile(meds, [0.025, 0.975], method="higher")
            out["low"], out["high"] = float(lo), None if np.isinf(hi) else float(hi)
    return out


def curve_band(curves: list[list[dict[str, float]]], metric: str, *, reps: int = 1000,
               seed: int = 0) -> dict[str, np.ndarray]:
    """The runs' curves on the union of their env-step grids (each run's value held from its
    last evaluation, as a step function; a grid point after a run's last evaluation leaves the
    run out), and across runs at each point the IQM with a 95 % bootstrap band."""
    rows = [[(r["transitions"], r[metric]) for r in c if metric in r and r["transitions"] > 0]
            for c in curves]
    rows = [r for r in rows if r]
    if not rows:
        return {"x": np.zeros(0), "iqm": np.zeros(0), "low": np.zeros(0), "high": np.zeros(0)}
    grid = np.unique(np.concatenate([[t for t, _ in r] for r in rows]))
    vals = np.full((len(rows), grid.size), np.nan)
    for i, r in enumerate(rows):
        t = np.array([a for a, _ in r])
        v = np.array([b for _, b in r])
        idx = np.searchsorted(t, grid, side="right") - 1
        ok = (idx >= 0) & (grid <= t[-1])
        vals[i, ok] = v[idx[ok]]
    rng = np.random.default_rng(seed)
    iqm, low, high = (np.full(grid.size, np.nan) for _ in range(3))
    for j in range(grid.size):
        col = vals[:, j][np.isfinite(vals[:, j])]
        if not col.size:
            continue
        iqm[j] = _iqm(col)
        if col.size > 1:
            boot = [_iqm(rng.choice(col, col.size)) for _ in range(reps)]
            low[j], high[j] = np.percentile(boot, [2.5, 97.5])
        else:
            low[j] = high[j] = col[0]
    return {"x": grid, "iqm": iqm, "low": low, "high": high}


def _iqm(x: np.ndarray) -> float:
    """Interquartile mean (scipy's 25 %-trimmed mean, as rliable's ``aggregate_iqm``)."""
    from scipy import stats

    return float(stats.trim_mean(np.asarray(x, dtype=float), proportiontocut=0.25))


def plot_curves(bands: dict[str, dict[str, np.ndarray]], path: Path, *, ylabel: str,
                title: str, thresholds: list[tuple[float, str]] = (),
                points: dict[str, tuple[float, float]] | None = None) -> Path:
    """Quality vs env steps (log x): one line per method (the IQM across seeds) with its
    shaded 95 % band; dotted lines at the thresholds; ``points``: single (steps, value) marks
    (a deterministic per-start solver)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    for i, (name, b) in enumerate(bands.items()):
        if not b["x"].size:
            continue
        c = f"C{i}"
        ax.step(b["x"], b["iqm"], where="post", color=c, lw=1.6, label=name)
        ax.plot(b["x"], b["iqm"], "o", ms=3, color=c)  # the evaluations
        ax.fill_between(b["x"], b["low"], b["high"], step="post", color=c, alpha=0.2, lw=0)
    for name, (x, y) in (points or {}).items():
        ax.plot([x], [y], "*", ms=13, color="k", label=name)
    for value, label in thresholds:
        ax.axhline(value, color="k", ls=":", lw=1)
        ax.text(0.01, value, label, transform=ax.get_yaxis_transform(), fontsize=7,
                va="bottom")
    ax.set_xscale("log")
    ax.set_xlabel("env steps (log scale)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_profiles(scores: dict[str, np.ndarray], path: Path, *, xlabel: str,
                  reps: int = 1000, seed: int = 0) -> Path:
    """rliable's performance profile: the fraction of (run, task) scores above tau, against
    tau, with 95 % stratified-bootstrap bands."""
    library, _ = _rliable()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores = {k: np.asarray(v, dtype=float).reshape(len(v), -1) for k, v in scores.items()
              if len(v)}
    allv = np.concatenate([v.ravel() for v in scores.values()])
    taus = np.linspace(allv.min(), allv.max(), 101)
    np.random.seed(seed)  # noqa: NPY002 (as above)
    prof, cis = library.create_performance_profile(scores, taus, reps=reps)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, k in enumerate(scores):
        ax.plot(taus, prof[k], color=f"C{i}", label=k)
        ax.fill_between(taus, cis[k][0], cis[k][1], color=f"C{i}", alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of scores > tau")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown(name: str, task: Any, results: dict[str, Any], figures: Path,
             base: Path | None = None) -> str:
    """rliable's view of one task (:mod:`gpslab.reports.stats`): per method the IQM and median
    of the final scores with 95 % stratified-bootstrap intervals and the env steps to each
    threshold; the IQM curves with shaded bands and the performance profiles as figures.
    ``task`` is a :class:`gpslab.scripts.compare.Task`; ``results`` the comparison's records of
    it (per method ``runs``, finished, and ``unfinished``, still training: their curves count
    towards the thresholds and the bands, their scores do not); figures go into ``figures``
    (linked relative to the folder ``base``, the table's; as given without)."""

    swept = {m: r["runs"] for m, r in results.items() if "runs" in r and r["runs"]}
    going = {m: r.get("unfinished") or [] for m, r in results.items() if r.get("unfinished")}
    scores = {m: np.array([[np.nan if v is None else v for v in r.get("scores") or [r["final"]]]
                           for r in runs], dtype=float) for m, runs in swept.items()}
    scores = {m: v[np.isfinite(v).all(axis=1)] for m, v in scores.items()}
    est = interval_estimates({m: v for m, v in scores.items() if len(v)})
    head = "| method | runs (scores) | IQM (95 % CI) | median (95 % CI) | " + " | ".join(
        f"env steps to {label}" for _, label in task.thresholds) + " |"
    lines = [f"#### {name}: statistics (rliable)", "",
             "IQM and median of the final scores (SUPERball: each belt face of each seed) with "
             "95 % bootstrap intervals over seeds; env steps to a threshold: the median over "
             "seeds (a seed that never reached it counts as never), shown when more than half "
             "reached it.", "", head,
             "|" + "---|" * (4 + len(task.thresholds))]
    for m in [*swept, *(k for k in going if k not in swept)]:
        runs = [*swept.get(m, []), *going.get(m, [])]
        cells = []
        for value, _ in task.thresholds:
            st = steps_to([r["curve"] for r in runs], task.metric, value)
            if "median" not in st:
                cells.append(f"not reached in {st['budget']:,.0f}" if not st["reached"] else
                             f"{st['reached']} of {st['runs']} reached it (in "
                             f"{', '.join(f'{h:,.0f}' for h in st['steps'] if h)})")
            else:
                hi = "never" if st.get("high", 0) is None else f"{st.get('high', 0):,.0f}"
                ci = f" ({st['low']:,.0f} - {hi})" if "low" in st else ""
                cells.append(f"{st['median']:,.0f}{ci}, {st['reached']} of {st['runs']}")
        e = est.get(m)
        count = f"{e['runs']} ({e['scores']})" if e else "0"
        if going.get(m):
            count += ", in progress: " + ", ".join(f"seed {r['seed']} at {r['transitions']:,}"
                                                   for r in going[m])
        iqm = (f"{e['iqm']:.3g} ({e['iqm_low']:.3g} - {e['iqm_high']:.3g}) | {e['median']:.3g} "
               f"({e['median_low']:.3g} - {e['median_high']:.3g})" if e else "- | -")
        lines.append(f"| {m.upper()} | {count} | {iqm} | " + " | ".join(cells) + " |")
    bands = {m.upper(): curve_band([r["curve"] for r in [*swept.get(m, []),
                                                                 *going.get(m, [])]],
                                         task.metric)
             for m in [*swept, *(k for k in going if k not in swept)]}
    points = {r.get("label", m): (r["transitions"], r["final"]) for m, r in results.items()
              if "starts" in r}
    curve = plot_curves(bands, figures / f"{name}_iqm.png", ylabel=task.label,
                              title=f"{name}: IQM across seeds, 95 % bootstrap bands",
                              thresholds=list(task.thresholds), points=points)
    out = [*lines, ""]
    def rel(p: Path) -> str:
        return str(p) if base is None else os.path.relpath(p, base)

    out.append(f"![{name} IQM curves]({rel(curve)})")
    usable = {m.upper(): v for m, v in scores.items() if len(v)}
    if len(usable) > 0 and np.ptp(np.concatenate([v.ravel() for v in usable.values()])) > 0:
        prof = plot_profiles(usable, figures / f"{name}_profile.png", xlabel=task.label)
        out.append(f"![{name} performance profiles]({rel(prof)})")
    return "\n".join(out)
