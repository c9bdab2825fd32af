"""Trajectory cost objects shared by environments (reward = -cost) and optimisers.

A cost is ``J(x, u) = sum_{t=0}^{N-1} l(x_t, u_t, t) + l_N(x_N)``. Subclasses implement the
batched values :meth:`Cost.running` and :meth:`Cost.terminal`; derivatives default to central
finite differences (batched over points and perturbations) and are overridden with analytic
ones where cheap. Shapes: ``x`` (B, n), ``u`` (B, m), ``t`` (B,) integer time indices.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["Cost", "NativeCost", "RunningDerivatives", "TerminalDerivatives", "fd_gradient_hessian"]


class RunningDerivatives(NamedTuple):
    """Value and derivatives of the running cost at B points.

    l (B,), lx (B, n), lu (B, m), lxx (B, n, n), luu (B, m, m), lux (B, m, n): the names of
    :class:`gpslab.lq.LQApproximation`'s cost fields.
    """

    l: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray


class TerminalDerivatives(NamedTuple):
    """Value and derivatives of the terminal cost at B points: l (B,), lx (B, n), lxx (B, n, n)
    (an LQ record's ``l_final``, ``vx``, ``vxx`` at one point)."""

    l: np.ndarray
    lx: np.ndarray
    lxx: np.ndarray


class NativeCost(NamedTuple):
    """A cost's running and terminal terms as C function pointers, for compiled rollouts.

    ``running`` and ``terminal`` are ctypes function pointers (e.g.
    ``numba.cfunc(...).ctypes``) with the C signatures ``double running(const double *x,
    const double *u, int64_t t, const double *params)`` and ``double terminal(const double
    *x, const double *params)``, returning :meth:`Cost.running` / :meth:`Cost.terminal` of one
    point (x (n,), u (m,), time index t) with the same operations. ``params`` is a contiguous
    float64 array passed through unchanged (weights, goal, ...). The optimisers that use it
    (iLQR's forward pass with a :class:`gpslab.simulator.NativeStep`) sum the terms in time
    order, so totals agree with :meth:`Cost.total` to rounding.
    """

    running: Any
    terminal: Any
    params: np.ndarray


def fd_gradient_hessian(f, z: np.ndarray, *, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, gradient and Hessian of a batched scalar function by central differences.

    ``f`` maps (K, d) -> (K,); it is called twice, on batches of ``B*2d`` and ``B*4d^2`` points
    (no Python loop over points). Returns value (B,), gradient (B, d), Hessian (B, d, d).
    """
    z = np.atleast_2d(np.asarray(z, dtype=float))
    B, d = z.shape
    E = np.eye(d) * eps
    val = np.asarray(f(z), dtype=float)
    zg = np.concatenate([z[:, None] + E, z[:, None] - E], axis=1).reshape(-1, d)
    fg = np.asarray(f(zg), dtype=float).reshape(B, 2, d)
    grad = (fg[:, 0] - fg[:, 1]) / (2 * eps)
    # f(z + ei + ej) - f(z + ei - ej) - f(z - ei + ej) + f(z - ei - ej), over all (i, j)
    pi, pj = E[:, None, :], E[None, :, :]
    offs = np.stack([pi + pj, pi - pj, -pi + pj, -pi - pj], axis=0)  # (4, d, d, d)
    zh = (z[:, None, None, None, :] + offs[None]).reshape(-1, d)
    fh = np.asarray(f(zh), dtype=float).reshape(B, 4, d, d)
    hess = (fh[:, 0] - fh[:, 1] - fh[:, 2] + fh[:, 3]) / (4 * eps * eps)
    hess = 0.5 * (hess + np.swapaxes(hess, 1, 2))
    return val, grad, hess


class Cost:
    """Base class of trajectory costs (see module docstring).

    Attributes
    ----------
    state_dim, action_dim : int
    horizon : int or None
        N, when the cost depends on it (time-varying weights).
    """

    state_dim: int
    action_dim: int
    horizon: int | None = None
    fd_eps: float = 1e-4

    # -- values -------------------------------------------------------------------------------
    def running(self, x: np.ndarray, u: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Running cost l(x_t, u_t, t): (B, n), (B, m), (B,) -> (B,)."""
        raise NotImplementedError

    def terminal(self, x: np.ndarray) -> np.ndarray:
        """Terminal cost l_N(x_N): (B, n) -> (B,). Zero unless overridden."""
        return np.zeros(np.atleast_2d(x).shape[0])

    def total(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | float:
        """Total cost of trajectories: x (..., T+1, n), u (..., T, m) -> (...) (float if unbatched)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        lead = x.shape[:-2]
        T = u.shape[-2]
        xs = x[..., :T, :].reshape(-1, x.shape[-1])
        us = u.reshape(-1, u.shape[-1])
        ts = np.broadcast_to(np.arange(T), lead + (T,)).reshape(-1)
        run = self.running(xs, us, ts).reshape(lead + (T,)).sum(axis=-1)
        fin = self.terminal(x[..., T, :].reshape(-1, x.shape[-1])).reshape(lead)
        out = run + fin
        return float(out) if out.ndim == 0 else out

    def native_cost(self) -> NativeCost | None:
        """Compiled form of :meth:`running` and :meth:`terminal` (see :class:`NativeCost`).

        None (the default): optimisers evaluate the cost through :meth:`total`. A subclass
        that overrides it must give the values of :meth:`running` and :meth:`terminal`.
        """
        return None

    # -- derivatives (finite differences unless overridden) -------------------------------------
    def running_derivatives(self, x: np.ndarray, u: np.ndarray, t: np.ndarray) -> RunningDerivatives:
        """Derivatives of :meth:`running` at B points (see :class:`RunningDerivatives`)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        t = np.broadcast_to(np.asarray(t), (x.shape[0],))
        n = x.shape[1]
        z = np.concatenate([x, u], axis=1)

        def f(zz):
            # perturbed points come point-major, so each point's time index is repeated
            k = zz.shape[0] // x.shape[0]
            return self.running(zz[:, :n], zz[:, n:], np.repeat(t, k))

        l, g, H = fd_gradient_hessian(f, z, eps=self.fd_eps)
        return RunningDerivatives(l, g[:, :n], g[:, n:], H[:, :n, :n], H[:, n:, n:], H[:, n:, :n])

    def terminal_derivatives(self, x: np.ndarray) -> TerminalDerivatives:
        """Derivatives of :meth:`terminal` at B points (see :class:`TerminalDerivatives`)."""
        l, g, H = fd_gradient_hessian(self.terminal, np.atleast_2d(x), eps=self.fd_eps)
        return TerminalDerivatives(l, g, H)
