"""Figures shared by experiments: phase plots, control plots, cost curves (matplotlib, Agg).

Every function draws on a given ``ax`` or, with ``path``, creates a figure, writes it (PNG by
default, any matplotlib format by suffix) and closes it. Angles follow the project convention
(theta = 0 hangs down, pi is upright); phase plots show theta wrapped to [-pi, pi) and draw no
line across the wrap.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless by default; figures are written to files
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpslab.validation import wrap_angle  # noqa: E402

__all__ = ["break_at_wrap", "control_plot", "cost_plot", "learning_curve_plot", "phase_plot",
           "quality_curve_plot"]


def break_at_wrap(theta: np.ndarray, theta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrap ``theta`` to [-pi, pi) and insert NaN where it jumps across the wrap.

    Returns arrays (one longer per jump) that matplotlib draws without the spurious line.
    """
    th = wrap_angle(np.asarray(theta, dtype=float))
    thd = np.asarray(theta_dot, dtype=float)
    jumps = np.nonzero(np.abs(np.diff(th)) > np.pi)[0] + 1
    return np.insert(th, jumps, np.nan), np.insert(thd, jumps, np.nan)


def _figure(ax, path, figsize=(6.0, 4.5)):
    if ax is not None:
        return ax.figure, ax, False
    fig, ax = plt.subplots(figsize=figsize, layout="constrained")
    return fig, ax, path is not None


def _finish(fig, path, own) -> Path | None:
    if path is None:
        return None
    from gpslab.serialization import atomic_write

    path = Path(path)
    with atomic_write(path, suffix=path.suffix) as tmp:  # a killed run keeps the earlier figure
        fig.savefig(tmp, dpi=120)
    if own:
        plt.close(fig)
    return path


def phase_plot(x: np.ndarray, x_init: np.ndarray | None = None, *, start=None, goal=None,
               ax=None, path: str | os.PathLike | None = None, title: str | None = None,
               label: str = "optimised", init_label: str = "initial",
               extra: Sequence[tuple[np.ndarray, str]] = (),
               band: tuple[float, float] | None = None) -> Path | None:
    """Phase plot theta (rad, [-pi, pi)) vs theta-dot (rad/s) of pendulum trajectories.

    ``x`` (T+1, 2) is drawn solid, ``x_init`` (T'+1, 2) dashed, ``extra`` as (x, label)
    dotted; ``start`` is marked '+', ``goal`` '*' (default: x[0] and none); ``band``
    (theta_band, speed) draws the target rectangle of the custom-behaviour task. Returns the
    path written, if any.
    """
    fig, ax, own = _figure(ax, path)
    x = np.asarray(x, dtype=float)
    if band is not None:
        b, s = band
        ax.plot([-b, b, b, -b, -b], [s, s, -s, -s, s], "-", color="tab:green", lw=1.0,
                alpha=0.8, label="target behaviour")
    if x_init is not None:
        xi = np.asarray(x_init, dtype=float)
        ax.plot(*break_at_wrap(xi[:, 0], xi[:, 1]), "--", color="tab:orange", lw=1.2,
                label=init_label)
    for xe, lab in extra:
        xe = np.asarray(xe, dtype=float)
        ax.plot(*break_at_wrap(xe[:, 0], xe[:, 1]), ":", lw=1.0, label=lab)
    ax.plot(*break_at_wrap(x[:, 0], x[:, 1]), "-", color="tab:blue", lw=1.8, label=label)
    s = x[0] if start is None else np.asarray(start, dtype=float)
    ax.plot(wrap_angle(s[0]), s[1], "+", color="k", ms=14, mew=2, label="start", zorder=5)
    if goal is not None:
        g = np.asarray(goal, dtype=float)
        gth = float(wrap_angle(g[0]))
        for gx in {gth, np.pi} if np.isclose(abs(gth), np.pi) else {gth}:
            ax.plot(gx, g[1], "*", color="tab:red", ms=14, label="goal" if gx == gth else None,
                    zorder=5)
    ax.set_xlim(-np.pi, np.pi)
    ax.set_xticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi],
                  [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"])
    ax.set_xlabel(r"$\theta$ (rad, 0 = hanging)")
    ax.set_ylabel(r"$\dot\theta$ (rad/s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return _finish(fig, path, own)


def control_plot(u: np.ndarray, u_init: np.ndarray | None = None, *, dt: float = 1.0,
                 limits: tuple[float, float] | None = None, ax=None,
                 path: str | os.PathLike | None = None, title: str | None = None,
                 label: str = "optimised", init_label: str = "initial",
                 ylabel: str = "torque (N m)") -> Path | None:
    """Controls over time: ``u`` (T, m) solid, ``u_init`` dashed, ``limits`` (low, high) as lines.

    The time axis is in seconds (``t * dt``); controls are drawn as steps (zero-order hold).
    """
    fig, ax, own = _figure(ax, path)
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    if u_init is not None:
        ui = np.asarray(u_init, dtype=float).reshape(len(u_init), -1)
        for j in range(ui.shape[1]):
            ax.step(np.arange(len(ui)) * dt, ui[:, j], "--", where="post", color="tab:orange",
                    lw=1.2, label=init_label if j == 0 else None)
    for j in range(u.shape[1]):
        ax.step(np.arange(len(u)) * dt, u[:, j], "-", where="post", color="tab:blue", lw=1.6,
                label=label if j == 0 else None)
    if limits is not None:
        for k, lim in enumerate(limits):
            ax.axhline(float(np.min(lim) if k == 0 else np.max(lim)), color="tab:red", ls=":",
                       lw=1.2, label="limits" if k == 0 else None)
    ax.set_xlabel("time (s)" if dt != 1.0 else "step")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return _finish(fig, path, own)


def cost_plot(costs: Sequence[float], *, ax=None, path: str | os.PathLike | None = None,
              title: str | None = None, xlabel: str = "iteration") -> Path | None:
    """Cost per iteration on a log scale (falls back to linear if a cost is <= 0)."""
    fig, ax, own = _figure(ax, path)
    c = np.asarray(costs, dtype=float)
    ax.plot(np.arange(len(c)), c, "o-", ms=3)
    if len(c) and np.all(c > 0):
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cost J")
    ax.grid(alpha=0.3, which="both")
    if title:
        ax.set_title(title)
    return _finish(fig, path, own)


def learning_curve_plot(transitions: Sequence[float], success: Sequence[float],
                        cost: Sequence[float] | None = None, *, ax=None,
                        path: str | os.PathLike | None = None, title: str | None = None,
                        label: str = "held-out success") -> Path | None:
    """Success rate (left axis, 0-1) and optionally a cost (right axis, log scale when
    positive) against simulator transitions (x axis), one point per training iteration."""
    fig, ax, own = _figure(ax, path)
    ax.plot(transitions, success, "o-", color="C0", label=label)
    ax.set_xlabel("simulator transitions")
    ax.set_ylabel("success rate", color="C0")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    if cost is not None:
        ax2 = ax.twinx()
        c = np.asarray(cost, dtype=float)
        ax2.plot(transitions, c, "s--", color="C1", label="cost")
        ax2.set_ylabel("mean cost", color="C1")
        if np.all(c > 0):
            ax2.set_yscale("log")
    if title:
        ax.set_title(title)
    return _finish(fig, path, own)


def quality_curve_plot(transitions: Sequence[float], values: Sequence[float], *,
                       ylabel: str, label: str = "policy", reference: float | None = None,
                       reference_label: str = "baseline", logx: bool = False, ax=None,
                       path: str | os.PathLike | None = None,
                       title: str | None = None) -> Path | None:
    """A quality measure (speed, return, ...) against simulator transitions, one point per
    training iteration, with an optional horizontal reference line (e.g. a scripted baseline)."""
    fig, ax, own = _figure(ax, path)
    ax.plot(transitions, values, "o-", color="C0", label=label)
    if reference is not None:
        ax.axhline(reference, color="C3", ls="--", label=reference_label)
    ax.set_xlabel("simulator transitions")
    ax.set_ylabel(ylabel)
    if logx:
        ax.set_xscale("log")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    if title:
        ax.set_title(title)
    return _finish(fig, path, own)
