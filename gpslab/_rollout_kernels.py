"""Compiled closed-loop rollouts through a simulator's native one-step transition.

The fast path of :func:`gpslab.sampling.sample` (numba, ``@njit(cache=True)``), used when the
simulator has a :class:`gpslab.simulator.NativeStep`: the same states as the batched
``step_state`` path, without Python overhead per time step. Tested equal to that path.

Row ``r`` of a batch follows controller ``ci[r]`` of a stack of C linear controllers from
``x0[r]``: ``u_t = clip(u_ref_t + alpha_r k_t + K_t dx_t + noise_{r,t}, low, high)``,
``x_{t+1} = f(x_t, u_t)``, ``dx_t = x_t (-) x_ref_t``. The step sizes ``alpha`` serve the
iLQR line search (one controller, several alphas); ``noise`` (additive control noise, drawn by
the caller) serves sampling for MDGPS.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gpslab.sampling import DIVERGED  # a frozen constant in the compiled code

__all__ = ["rollout_native", "rollout_native_cost", "transitions_of"]


def transitions_of(X: np.ndarray, finite: np.ndarray) -> int:
    """Transitions a compiled batch evaluated: T per finite row; a row that stopped evaluated
    its steps up to and including the one that gave the first diverged state (NaN from there
    on in ``X``)."""
    R, T1 = X.shape[0], X.shape[1]
    if finite.all():
        return R * (T1 - 1)
    ok = np.all(np.isfinite(X), axis=2)  # (R, T+1); NaN from the failing step on
    return int(np.where(finite, T1 - 1, np.argmin(ok, axis=1)).sum())


@njit(cache=True)
def rollout_native(step, diff, has_diff, params, x0, ci, x_ref, u_ref, k, alpha, K, noise, low,
                   high):
    """Rollouts of R rows (see the module docstring).

    ``step`` and ``diff`` are C function pointers (ctypes) with the signature
    ``void f(const double* a, const double* b, const double* params, double* out)`` computing
    ``out = f(x=a, u=b)`` and ``out = a - b`` in the tangent space (``has_diff=False``: plain
    subtraction; ``diff`` is then not called). Shapes: x0 (R, n) or (1, n) (shared by all
    rows), ci (R,) int, x_ref (C, T+1, n), u_ref (C, T, m), k (C, T, m), alpha (R,), K
    (C, T, m, n), noise (R, T, m) additive control noise or (0, T, m) for none, low/high (m,).

    Returns ``X`` (R, T+1, n), ``U`` (R, T, m) and ``finite`` (R,) bool; a row that produced a
    non-finite state stops there and is NaN from there on (:func:`transitions_of` counts the
    transitions a batch evaluated).
    """
    R, n = ci.shape[0], x0.shape[1]
    T, m = u_ref.shape[1], u_ref.shape[2]
    has_noise = noise.shape[0] > 0
    shared_x0 = x0.shape[0] == 1
    X = np.full((R, T + 1, n), np.nan)
    U = np.full((R, T, m), np.nan)
    finite = np.ones(R, dtype=np.bool_)
    xt = np.empty(n)
    xr = np.empty(n)
    dx = np.empty(n)
    ut = np.empty(m)
    out = np.empty(n)
    for r in range(R):
        c = ci[r]
        a = alpha[r]
        r0 = 0 if shared_x0 else r
        xt[:] = x0[r0]
        X[r, 0] = x0[r0]
        for t in range(T):
            if has_diff:
                xr[:] = x_ref[c, t]
                diff(xt.ctypes, xr.ctypes, params.ctypes, dx.ctypes)
            else:
                for i in range(n):
                    dx[i] = xt[i] - x_ref[c, t, i]
            for i in range(m):
                s = u_ref[c, t, i] + a * k[c, t, i]
                if has_noise:
                    s += noise[r, t, i]
                for j in range(n):
                    s += K[c, t, i, j] * dx[j]
                ut[i] = min(max(s, low[i]), high[i])
            step(xt.ctypes, ut.ctypes, params.ctypes, out.ctypes)
            ok = True
            for i in range(n):
                if not abs(out[i]) <= DIVERGED:  # also NaN
                    ok = False
            if not ok:
                finite[r] = False
                break
            for i in range(m):
                U[r, t, i] = ut[i]
            for i in range(n):
                X[r, t + 1, i] = out[i]
                xt[i] = out[i]
    return X, U, finite


@njit(cache=True)
def rollout_native_cost(step, diff, has_diff, params, running, terminal, cost_params, x0, ci,
                        x_ref, u_ref, k, alpha, K, noise, low, high):
    """:func:`rollout_native` that also returns each row's total cost (inf where not finite).

    ``running`` and ``terminal`` are C function pointers (:class:`gpslab.costs.NativeCost`),
    ``double running(const double* x, const double* u, int64 t, const double* params)`` and
    ``double terminal(const double* x, const double* params)``; the cost
    ``sum_t running(x_t, u_t, t) + terminal(x_T)`` is summed in time order.

    The loop body repeats :func:`rollout_native`'s on purpose: factoring it into helpers that
    take the C function pointers as arguments was measured 1.4x slower on the iLQR benchmark
    (numba does not inline across them).

    Returns ``X``, ``U``, ``finite`` as :func:`rollout_native` and ``costs`` (R,).
    """
    R, n = ci.shape[0], x0.shape[1]
    T, m = u_ref.shape[1], u_ref.shape[2]
    has_noise = noise.shape[0] > 0
    shared_x0 = x0.shape[0] == 1
    X = np.full((R, T + 1, n), np.nan)
    U = np.full((R, T, m), np.nan)
    finite = np.ones(R, dtype=np.bool_)
    costs = np.full(R, np.inf)
    xt = np.empty(n)
    xr = np.empty(n)
    dx = np.empty(n)
    ut = np.empty(m)
    out = np.empty(n)
    for r in range(R):
        c = ci[r]
        a = alpha[r]
        r0 = 0 if shared_x0 else r
        xt[:] = x0[r0]
        X[r, 0] = x0[r0]
        run = 0.0
        for t in range(T):
            if has_diff:
                xr[:] = x_ref[c, t]
                diff(xt.ctypes, xr.ctypes, params.ctypes, dx.ctypes)
            else:
                for i in range(n):
                    dx[i] = xt[i] - x_ref[c, t, i]
            for i in range(m):
                s = u_ref[c, t, i] + a * k[c, t, i]
                if has_noise:
                    s += noise[r, t, i]
                for j in range(n):
                    s += K[c, t, i, j] * dx[j]
                ut[i] = min(max(s, low[i]), high[i])
            run += running(xt.ctypes, ut.ctypes, t, cost_params.ctypes)
            step(xt.ctypes, ut.ctypes, params.ctypes, out.ctypes)
            ok = True
            for i in range(n):
                if not abs(out[i]) <= DIVERGED:  # also NaN
                    ok = False
            if not ok:
                finite[r] = False
                break
            for i in range(m):
                U[r, t, i] = ut[i]
            for i in range(n):
                X[r, t + 1, i] = out[i]
                xt[i] = out[i]
        if finite[r]:
            J = run + terminal(xt.ctypes, cost_params.ctypes)
            if np.isfinite(J):
                costs[r] = J
    return X, U, finite, costs
