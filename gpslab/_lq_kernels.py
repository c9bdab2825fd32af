"""Compiled kernels of the LQ backward pass: Q_uu regularisation, the box-constrained QP and
the iLQR/DDP Riccati sweep (numba, ``@njit(cache=True)``: compiled once per machine).

Plain functions on arrays, kept apart from classes so they can be tested against the readable
reference :func:`gpslab.backward.backward_pass_reference` and benchmarked alone. Callers use
:func:`gpslab.backward.backward_pass`, which takes a :class:`gpslab.lq.LQApproximation`.

Shapes: horizon T, state size n, control size m; ``fx`` (T, n, n), ``fu`` (T, n, m), ``lx``
(T, n), ``lu`` (T, m), ``lxx`` (T, n, n), ``luu`` (T, m, m), ``lux`` (T, m, n), gains ``K``
(T, m, n), feed-forward ``k`` (T, m). Equations are thesis 3.9-3.17 with the value update
written for arbitrary (K, k) as in Tassa, Mansard & Todorov (2014), "Control-limited
differential dynamic programming", so that it stays exact when the box QP clamps controls.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["BLAS_MIN_STATE", "MODE_BOXQP", "MODE_CLAMP", "backward_pass", "box_qp", "regularized_inverse"]

#: state size from which the backward pass's O(n^3) products (V_xx f_x, f_x' V_xx f_x, ...) go
#: through BLAS (numba's np.dot) instead of the scalar loops: SUPERball's n = 84 pass is about
#: 5x faster that way; small systems keep the loops, whose results (and every published number
#: of them) stay bit for bit what they were. Both paths are tested against the reference.
BLAS_MIN_STATE = 16

MODE_BOXQP = 0  # box-constrained QP on du inside the backward pass (Tassa et al. 2014)
MODE_CLAMP = 1  # unconstrained step; the forward pass clips the controls


@njit(cache=True)
def _regularize(Q, lam, H, Hinv):
    """H = V diag(max(w, 0) + lam) V^T and its inverse for a symmetric Q (m, m) (thesis 3.3)."""
    m = Q.shape[0]
    if m == 1:
        h = max(Q[0, 0], 0.0) + lam
        H[0, 0] = h
        Hinv[0, 0] = 1.0 / h
        return
    w, V = np.linalg.eigh(Q)
    for i in range(m):
        w[i] = max(w[i], 0.0) + lam
    for i in range(m):
        for j in range(m):
            s = 0.0
            si = 0.0
            for e in range(m):
                s += V[i, e] * w[e] * V[j, e]
                si += V[i, e] * V[j, e] / w[e]
            H[i, j] = s
            Hinv[i, j] = si


def regularized_inverse(Q: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Regularised ``Q_uu`` (m, m) and its inverse by eigen-decomposition (thesis 3.3).

    Non-positive eigenvalues are set to 0 and ``lam`` (> 0) is added to every eigenvalue.
    Returns ``(H, H^{-1})``.
    """
    Q = np.ascontiguousarray(0.5 * (Q + Q.T), dtype=float)
    H = np.empty_like(Q)
    Hinv = np.empty_like(Q)
    _regularize(Q, float(lam), H, Hinv)
    return H, Hinv


@njit(cache=True)
def _chol_solve_free(H, free, rhs, out, idx, L, y):
    """Solve H[free, free] out[free] = rhs[free] by Cholesky (H symmetric positive definite).

    ``rhs`` (m, c) columns; rows of ``out`` (m, c) outside ``free`` are set to 0. ``idx``
    (m,) int, ``L`` (m, m), ``y`` (m,) are workspace. Returns False when the factorisation
    fails (H not positive definite on the free block).
    """
    m = H.shape[0]
    nf = 0
    for i in range(m):
        if free[i]:
            idx[nf] = i
            nf += 1
    for i in range(nf):
        for j in range(i + 1):
            s = H[idx[i], idx[j]]
            for q in range(j):
                s -= L[i, q] * L[j, q]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    c = rhs.shape[1]
    out[:, :] = 0.0
    for col in range(c):
        for i in range(nf):
            s = rhs[idx[i], col]
            for q in range(i):
                s -= L[i, q] * y[q]
            y[i] = s / L[i, i]
        for i in range(nf - 1, -1, -1):
            s = y[i]
            for q in range(i + 1, nf):
                s -= L[q, i] * y[q]
            y[i] = s / L[i, i]
        for i in range(nf):
            out[idx[i], col] = y[i]
    return True


@njit(cache=True)
def _qp_value(H, g, x):
    m = g.shape[0]
    v = 0.0
    for i in range(m):
        hx = 0.0
        for j in range(m):
            hx += H[i, j] * x[j]
        v += x[i] * (g[i] + 0.5 * hx)
    return v


@njit(cache=True)
def _box_qp(H, g, lower, upper, x0, x, free, grad, search, rhs, xc, idx, L, y, max_iter,
            min_grad, min_rel_improve, step_dec, min_step, armijo):
    """:func:`box_qp` on preallocated outputs ``x``, ``free`` and workspace; returns ok."""
    m = g.shape[0]
    for i in range(m):
        xi = x0[i] if np.isfinite(x0[i]) else 0.0
        x[i] = min(max(xi, lower[i]), upper[i])
        free[i] = True
    value = _qp_value(H, g, x)
    old_value = 0.0
    gscale = 0.0  # min_grad is relative to |g|: the QP scaled by c has the same minimiser
    for i in range(m):
        gscale += g[i] * g[i]
    gscale = np.sqrt(gscale)
    for it in range(max_iter):
        if it > 0 and (old_value - value) < min_rel_improve * abs(old_value):
            break
        old_value = value
        for i in range(m):
            s = g[i]
            for j in range(m):
                s += H[i, j] * x[j]
            grad[i] = s
        n_free = 0
        for i in range(m):
            clamped = (x[i] <= lower[i] and grad[i] > 0.0) or (x[i] >= upper[i] and grad[i] < 0.0)
            free[i] = not clamped
            if free[i]:
                n_free += 1
        if n_free == 0:
            break
        gnorm = 0.0
        for i in range(m):
            if free[i]:
                gnorm += grad[i] * grad[i]
        if np.sqrt(gnorm) <= min_grad * gscale:
            break
        # Newton step on the free set with the clamped dims held: g + H x_clamped
        for i in range(m):
            s = g[i]
            for j in range(m):
                if not free[j]:
                    s += H[i, j] * x[j]
            rhs[i, 0] = -s
        if not _chol_solve_free(H, free, rhs, search, idx, L, y):
            return False
        sdotg = 0.0
        for i in range(m):
            if free[i]:
                search[i, 0] -= x[i]
            else:
                search[i, 0] = 0.0
            sdotg += search[i, 0] * grad[i]
        if sdotg >= 0.0:  # no descent left (numerical noise)
            break
        step = 1.0
        while True:
            for i in range(m):
                xc[i] = min(max(x[i] + step * search[i, 0], lower[i]), upper[i])
            vc = _qp_value(H, g, xc)
            if (vc - value) / (step * sdotg) >= armijo:
                break
            step *= step_dec
            if step < min_step:
                return True
        for i in range(m):
            x[i] = xc[i]
        value = vc
    # final free set at the solution: these rows get feedback gains
    for i in range(m):
        s = g[i]
        for j in range(m):
            s += H[i, j] * x[j]
        clamped = (x[i] <= lower[i] and s > 0.0) or (x[i] >= upper[i] and s < 0.0)
        free[i] = not clamped
    return True


@njit(cache=True)
def box_qp(H, g, lower, upper, x0, max_iter=100, min_grad=1e-10, min_rel_improve=1e-10,
           step_dec=0.6, min_step=1e-22, armijo=0.1):
    """Projected-Newton solve of ``min 0.5 x'Hx + g'x  s.t.  lower <= x <= upper``.

    The algorithm of Tassa et al. (2014, Alg. 1): Newton steps on the free set, a projected
    Armijo line search, the free set re-identified each iteration. ``H`` (m, m) must be
    symmetric positive definite (the regularised Q_uu is). ``x0`` (m,) warm start.

    Returns ``(x (m,), free (m,) bool, ok)``: the minimiser, the dimensions that are not
    clamped at a bound by a gradient pushing outwards, and False if a factorisation failed.
    """
    m = g.shape[0]
    x = np.empty(m)
    free = np.ones(m, dtype=np.bool_)
    ok = _box_qp(H, g, lower, upper, x0, x, free, np.empty(m), np.empty((m, 1)),
                 np.empty((m, 1)), np.empty(m), np.empty(m, dtype=np.int64), np.zeros((m, m)),
                 np.empty(m), max_iter, min_grad, min_rel_improve, step_dec, min_step, armijo)
    return x, free, ok


@njit(cache=True)
def backward_pass(fx, fu, lx, lu, lxx, luu, lux, vx_final, vxx_final, lam, u_bar, low, high,
                  mode, k_warm, fxx, fuu, fux, second_order, fc, has_fc, blas_min_state):
    """Riccati-like backward pass of iLQR (thesis 3.9-3.17) or DDP (``second_order``).

    Parameters
    ----------
    fx (T, n, n), fu (T, n, m) : dynamics Jacobians along the nominal trajectory.
    lx, lu, lxx, luu, lux : running-cost derivatives (shapes in the module docstring).
    vx_final (n,), vxx_final (n, n) : terminal-cost gradient and Hessian (V at t = T).
    lam : float > 0
        Regulariser added to the clamped eigenvalues of Q_uu (thesis 3.3).
    u_bar (T, m), low (m,), high (m,) : nominal controls and limits (box-QP bounds on du are
        ``low - u_bar_t <= du <= high - u_bar_t``; infinite limits are fine).
    mode : int
        :data:`MODE_BOXQP` (clamped dims get zero feedback rows) or :data:`MODE_CLAMP`.
    k_warm (T, m) : warm start of the box QP (the previous iteration's k).
    fxx (T, n, n, n), fuu (T, n, m, m), fux (T, n, m, n) : second-order dynamics terms, used
        only when ``second_order`` (pass zero-size arrays otherwise).
    blas_min_state : from this state size on, the O(n^3) products go through BLAS
        (:data:`BLAS_MIN_STATE` by default in :func:`gpslab.backward.backward_pass`).

    Returns
    -------
    K (T, m, n), k (T, m), dV (2,), fail_t, n_clamped
        ``dV = (sum k'Q_u, sum 1/2 k'Q_uu k)``: the model's cost change for step size alpha is
        ``alpha dV[0] + alpha^2 dV[1]`` (negative). ``fail_t`` is -1, or the time step at
        which a non-finite Q appeared (the pass stops there). ``n_clamped`` counts the
        (t, i) controls clamped by the box QP.
    """
    T = fx.shape[0]
    n = fx.shape[1]
    m = fu.shape[2]
    K = np.zeros((T, m, n))
    Quu_out = np.zeros((T, m, m))
    Vxe = np.empty(n)  # V_x' + V_xx' fc_t: the value gradient where the affine dynamics land
    k = np.zeros((T, m))
    dV = np.zeros(2)
    Vx = vx_final.copy()
    Vxx = vxx_final.copy()
    Qx = np.empty(n)
    Qu = np.empty(m)
    Qxx = np.empty((n, n))
    Quu = np.empty((m, m))
    Qux = np.empty((m, n))
    VF = np.empty((n, n))  # Vxx fx
    VB = np.empty((n, m))  # Vxx fu
    H = np.empty((m, m))
    Hinv = np.empty((m, m))
    lower = np.empty(m)
    upper = np.empty(m)
    kt = np.empty(m)
    Kt = np.empty((m, n))
    QuuK = np.empty((m, n))
    Quuk = np.empty(m)
    negQux = np.empty((m, n))
    # box-QP workspace
    qx = np.empty(m)
    free = np.ones(m, dtype=np.bool_)
    grad = np.empty(m)
    search = np.empty((m, 1))
    rhs = np.empty((m, 1))
    xc = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    L = np.zeros((m, m))
    y = np.empty(m)
    n_clamped = 0
    for t in range(T - 1, -1, -1):
        A = fx[t]
        B = fu[t]
        for i in range(n):
            s = Vx[i]
            if has_fc:
                for q in range(n):
                    s += Vxx[i, q] * fc[t, q]
            Vxe[i] = s
        if n >= blas_min_state:  # the O(n^3) products through BLAS (BLAS_MIN_STATE)
            VF[:, :] = np.dot(Vxx, A)
            VB[:, :] = np.dot(Vxx, B)
            At = np.ascontiguousarray(A.T)
            Bt = np.ascontiguousarray(B.T)
            Qx[:] = lx[t] + np.dot(At, Vxe)
            Qxx[:, :] = lxx[t] + np.dot(At, VF)
            Qu[:] = lu[t] + np.dot(Bt, Vxe)
            Quu[:, :] = luu[t] + np.dot(Bt, VB)
            Qux[:, :] = lux[t] + np.dot(Bt, VF)
        else:
            for i in range(n):
                for j in range(n):
                    s = 0.0
                    for q in range(n):
                        s += Vxx[i, q] * A[q, j]
                    VF[i, j] = s
                for j in range(m):
                    s = 0.0
                    for q in range(n):
                        s += Vxx[i, q] * B[q, j]
                    VB[i, j] = s
            for i in range(n):
                s = lx[t, i]
                for q in range(n):
                    s += A[q, i] * Vxe[q]
                Qx[i] = s
                for j in range(n):
                    s = lxx[t, i, j]
                    for q in range(n):
                        s += A[q, i] * VF[q, j]
                    Qxx[i, j] = s
            for i in range(m):
                s = lu[t, i]
                for q in range(n):
                    s += B[q, i] * Vxe[q]
                Qu[i] = s
                for j in range(m):
                    s = luu[t, i, j]
                    for q in range(n):
                        s += B[q, i] * VB[q, j]
                    Quu[i, j] = s
                for j in range(n):
                    s = lux[t, i, j]
                    for q in range(n):
                        s += B[q, i] * VF[q, j]
                    Qux[i, j] = s
        if second_order:  # the V_x' f_.. terms of 3.11-3.13 kept by DDP
            for c in range(n):
                v = Vxe[c]
                for i in range(n):
                    for j in range(n):
                        Qxx[i, j] += v * fxx[t, c, i, j]
                for i in range(m):
                    for j in range(m):
                        Quu[i, j] += v * fuu[t, c, i, j]
                    for j in range(n):
                        Qux[i, j] += v * fux[t, c, i, j]
        finite = True
        for i in range(m):
            if not np.isfinite(Qu[i]):
                finite = False
            for j in range(m):
                if not np.isfinite(Quu[i, j]):
                    finite = False
            for j in range(n):
                if not np.isfinite(Qux[i, j]):
                    finite = False
        for i in range(m):
            for j in range(i + 1, m):
                s = 0.5 * (Quu[i, j] + Quu[j, i])
                Quu[i, j] = s
                Quu[j, i] = s
        for i in range(m):
            for j in range(m):
                Quu_out[t, i, j] = Quu[i, j]
        if not finite:
            return K, k, dV, t, n_clamped, Quu_out
        _regularize(Quu, lam, H, Hinv)
        if mode == MODE_BOXQP and m == 1:  # the 1-D box QP is a clipped Newton step
            h = H[0, 0]
            lo, hi = low[0] - u_bar[t, 0], high[0] - u_bar[t, 0]
            x1 = min(max(-Qu[0] / h, lo), hi)
            g1 = Qu[0] + h * x1
            kt[0] = x1
            if (x1 <= lo and g1 > 0.0) or (x1 >= hi and g1 < 0.0):
                n_clamped += 1
                for c in range(n):
                    Kt[0, c] = 0.0
            else:
                for c in range(n):
                    Kt[0, c] = -Qux[0, c] / h
        elif mode == MODE_BOXQP:
            for i in range(m):
                lower[i] = low[i] - u_bar[t, i]
                upper[i] = high[i] - u_bar[t, i]
            ok = _box_qp(H, Qu, lower, upper, k_warm[t], qx, free, grad, search, rhs, xc, idx,
                         L, y, 100, 1e-10, 1e-10, 0.6, 1e-22, 0.1)
            if not ok:
                return K, k, dV, t, n_clamped, Quu_out
            for i in range(m):
                kt[i] = qx[i]
                if not free[i]:
                    n_clamped += 1
                for j in range(n):
                    negQux[i, j] = -Qux[i, j]
            if not _chol_solve_free(H, free, negQux, Kt, idx, L, y):
                return K, k, dV, t, n_clamped, Quu_out
        else:
            for i in range(m):
                s = 0.0
                for j in range(m):
                    s -= Hinv[i, j] * Qu[j]
                kt[i] = s
                for c in range(n):
                    s = 0.0
                    for j in range(m):
                        s -= Hinv[i, j] * Qux[j, c]
                    Kt[i, c] = s
        # expected change and value update for arbitrary (K, k) (Tassa et al. 2014, eq. 11)
        for i in range(m):
            s = 0.0
            for j in range(m):
                s += Quu[i, j] * kt[j]
            Quuk[i] = s
            for c in range(n):
                s = 0.0
                for j in range(m):
                    s += Quu[i, j] * Kt[j, c]
                QuuK[i, c] = s
        for i in range(m):
            dV[0] += kt[i] * Qu[i]
            dV[1] += 0.5 * kt[i] * Quuk[i]
        for a in range(n):
            s = Qx[a]
            for i in range(m):
                s += Kt[i, a] * Quuk[i] + Kt[i, a] * Qu[i] + Qux[i, a] * kt[i]
            Vx[a] = s
        for a in range(n):
            for b in range(a, n):
                s = Qxx[a, b]
                for i in range(m):
                    s += Kt[i, a] * QuuK[i, b] + Kt[i, a] * Qux[i, b] + Qux[i, a] * Kt[i, b]
                Vxx[a, b] = s
        for a in range(n):
            for b in range(a):
                # symmetrise: the lower triangle of Qxx may differ from the upper by rounding
                s = Qxx[a, b]
                for i in range(m):
                    s += Kt[i, a] * QuuK[i, b] + Kt[i, a] * Qux[i, b] + Qux[i, a] * Kt[i, b]
                v = 0.5 * (s + Vxx[b, a])
                Vxx[a, b] = v
                Vxx[b, a] = v
        for i in range(m):
            k[t, i] = kt[i]
            for c in range(n):
                K[t, i, c] = Kt[i, c]
    return K, k, dV, -1, n_clamped, Quu_out
