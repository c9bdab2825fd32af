"""The iLQR / DDP backward pass: a readable reference and the compiled kernel behind one call.

:func:`backward_pass` is what optimisers call: it takes a :class:`gpslab.lq.LQApproximation`
and runs the compiled kernel (:mod:`gpslab._lq_kernels`). :func:`backward_pass_reference` is
the same computation in plain numpy, one line per thesis equation, for reading and for testing
the kernel against (equal to 1e-10 on random problems, ``tests/test_backward.py``).

Conventions are those of :mod:`gpslab.lq` (1/2 factors in the quadratic model, gains acting on
deviations from the reference: ``u_t = u_ref_t + alpha k_t + K_t dx_t``, thesis 3.18).
Q_uu is regularised by eigen-decomposition with non-positive eigenvalues clamped to 0 and the
Levenberg-Marquardt ``lam`` added (thesis 3.3); with control limits the step is a box-
constrained QP on du (Tassa, Mansard & Todorov 2014) and clamped controls get no feedback. The
value update is written for arbitrary (K, k) (Tassa et al. 2014, eq. 11), which equals
3.16-3.17 when nothing is clamped.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gpslab import _fastpath
from gpslab import _lq_kernels as kernels
from gpslab.lq import LQApproximation

__all__ = ["BackwardResult", "MODES", "backward_pass", "backward_pass_reference", "box_qp_reference"]

#: control-limit handling: box-constrained QP inside the pass, or unconstrained (clip later)
MODES = {"boxqp": kernels.MODE_BOXQP, "clamp": kernels.MODE_CLAMP}


class BackwardResult(NamedTuple):
    """Result of a backward pass.

    K (T, m, n), k (T, m) : gains and feed-forward steps.
    dV (2,) : ``(sum_t k'Q_u, sum_t 1/2 k'Q_uu k)``; the model's cost change for step size
        alpha is ``alpha dV[0] + alpha^2 dV[1]`` (3.15 summed, negative).
    fail_t : -1, or the time step where a non-finite Q appeared (the pass stopped there), or
        where the gains themselves came out non-finite (a tiny ``lam`` on a singular Q_uu can
        overflow k at t = 0, where no later step would see it), or 0 when only the predicted
        change dV overflowed (a strongly indefinite Q_uu under a small ``lam`` makes V, and
        with it the gains, grow geometrically backwards in time): a failed pass either way,
        to be retried with a larger ``lam``.
    n_clamped : (t, i) controls clamped by the box QP.
    Quu (T, m, m) : the symmetrised Q_uu before regularisation (3.12); the KL-constrained
        C-step of MDGPS needs it to be positive definite and uses its inverse as the
        controller's covariance.
    """

    K: np.ndarray
    k: np.ndarray
    dV: np.ndarray
    fail_t: int
    n_clamped: int
    Quu: np.ndarray


def _check_lam(lam) -> float:
    """``lam`` as a float; ``ValueError`` unless finite and > 0 (at 0 a singular Q_uu divides
    by zero inside the kernel; below it the "regularised" Q_uu may be indefinite)."""
    try:
        value = float(lam)
    except (TypeError, ValueError):
        raise TypeError(f"lam must be a number, got {lam!r}") from None
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"lam must be finite and > 0, got {lam!r}")
    return value


def _gains_fail_t(K: np.ndarray, k: np.ndarray, dV: np.ndarray, fail_t: int) -> int:
    """``fail_t``, or, when the pass reported none, the last step with non-finite gains, or 0
    when only ``dV`` is non-finite (see :class:`BackwardResult`)."""
    if fail_t >= 0 or np.isfinite(K.sum() + k.sum() + dV.sum()):
        return fail_t
    bad = ~(np.all(np.isfinite(K), axis=(1, 2)) & np.all(np.isfinite(k), axis=1))
    if bad.any():
        return int(np.flatnonzero(bad)[-1])
    return 0 if not np.all(np.isfinite(dV)) else fail_t


def backward_pass(lq: LQApproximation, lam: float, low: np.ndarray, high: np.ndarray, *,
                  mode: str = "boxqp", k_warm: np.ndarray | None = None,
                  blas_min_state: int | None = None) -> BackwardResult:
    """Compiled backward pass along ``lq`` (see the module docstring).

    ``lam`` > 0 the regulariser (``ValueError`` otherwise); ``low``/``high`` (m,) control
    limits (box bounds on du are ``low - u_ref_t <= du <= high - u_ref_t``; infinite limits
    are fine); ``mode`` "boxqp" or "clamp"; ``k_warm`` (T, m) warm start of the box QP (the
    previous iteration's k); ``blas_min_state``: the state size from which the kernel
    multiplies through BLAS (default :data:`gpslab._lq_kernels.BLAS_MIN_STATE`; the benchmark
    sets it to compare the two paths).
    The DDP terms are used when ``lq`` has them, and the defect ``lq.fc`` (affine dynamics
    ``dx' = fx dx + fu du + fc``, e.g. dynamics fitted from samples) when it is not None.
    """
    lam = _check_lam(lam)
    n, m = lq.state_dim, lq.action_dim
    second = lq.second_order
    # the compiled kernel has one signature: absent DDP terms and defect are zero-size arrays
    fxx, fuu, fux = (lq.fxx, lq.fuu, lq.fux) if second else _fastpath.no_second_order(n, m)
    has_fc = lq.fc is not None
    fc = lq.fc if has_fc else _fastpath.no_defect(n)
    k_warm = np.zeros(lq.u_ref.shape) if k_warm is None else np.ascontiguousarray(k_warm,
                                                                                   dtype=float)
    low = np.ascontiguousarray(low, dtype=float)
    high = np.ascontiguousarray(high, dtype=float)
    K, k, dV, fail_t, n_clamped, Quu = kernels.backward_pass(
        lq.fx, lq.fu, lq.lx, lq.lu, lq.lxx, lq.luu, lq.lux, lq.vx, lq.vxx, lam, lq.u_ref,
        low, high, MODES[mode], k_warm, fxx, fuu, fux, second, fc, has_fc,
        kernels.BLAS_MIN_STATE if blas_min_state is None else int(blas_min_state))
    return BackwardResult(K, k, dV, _gains_fail_t(K, k, dV, fail_t), n_clamped, Quu)


# ------------------------------------------------------------------------------- reference ----
def _regularized(Quu: np.ndarray, lam: float) -> np.ndarray:
    """Q_uu with its eigenvalues clamped at 0 and ``lam`` added (thesis 3.3)."""
    w, V = np.linalg.eigh(Quu)
    return (V * (np.maximum(w, 0.0) + lam)) @ V.T


def box_qp_reference(H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                     x0: np.ndarray, max_iter: int = 100, min_grad: float = 1e-10,
                     min_rel_improve: float = 1e-10, step_dec: float = 0.6,
                     min_step: float = 1e-22, armijo: float = 0.1):
    """``min 1/2 x'Hx + g'x  s.t. lower <= x <= upper`` by projected Newton (Tassa et al. 2014,
    Alg. 1), in numpy. Returns ``(x, free)``: the minimiser and the dimensions not clamped at
    a bound by a gradient pushing outwards. ``min_grad`` is relative to ``|g|`` (Tassa's is
    absolute, which returned the warm start for any QP whose gradient is below it: weights of
    1e-7 made iLQR stop before its first step); ``min_rel_improve`` is relative already."""
    value = lambda x: float(x @ (g + 0.5 * H @ x))  # noqa: E731
    x = np.clip(np.where(np.isfinite(x0), x0, 0.0), lower, upper)
    v, v_old = value(x), 0.0
    for it in range(max_iter):
        if it > 0 and (v_old - v) < min_rel_improve * abs(v_old):
            break
        v_old = v
        grad = g + H @ x
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        if not free.any() or np.linalg.norm(grad[free]) <= min_grad * np.linalg.norm(g):
            break
        # Newton step on the free dims with the clamped ones held
        search = np.zeros_like(x)
        rhs = -(g + H[:, clamped] @ x[clamped])
        search[free] = np.linalg.solve(H[np.ix_(free, free)], rhs[free]) - x[free]
        sdotg = float(search @ grad)
        if sdotg >= 0:
            break
        step = 1.0
        while True:  # projected Armijo line search
            xc = np.clip(x + step * search, lower, upper)
            vc = value(xc)
            if (vc - v) / (step * sdotg) >= armijo:
                break
            step *= step_dec
            if step < min_step:
                return x, ~(((x <= lower) & (g + H @ x > 0)) | ((x >= upper) & (g + H @ x < 0)))
        x, v = xc, vc
    grad = g + H @ x
    return x, ~(((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0)))


def backward_pass_reference(lq: LQApproximation, lam: float, low: np.ndarray, high: np.ndarray,
                            *, mode: str = "boxqp", k_warm: np.ndarray | None = None
                            ) -> BackwardResult:
    """:func:`backward_pass` in plain numpy, one line per equation (slow; for reading/tests)."""
    lam = _check_lam(lam)
    T, n, m = lq.horizon, lq.state_dim, lq.action_dim
    K = np.zeros((T, m, n))
    k = np.zeros((T, m))
    Quu_all = np.zeros((T, m, m))
    dV = np.zeros(2)
    n_clamped = 0
    Vx, Vxx = lq.vx.copy(), lq.vxx.copy()  # V at t = T: the terminal cost's expansion
    kw = np.zeros((T, m)) if k_warm is None else k_warm
    for t in range(T - 1, -1, -1):
        A, B = lq.fx[t], lq.fu[t]
        if lq.fc is not None:  # affine dynamics: V' expanded where dx' = A dx + B du + fc lands
            Vx = Vx + Vxx @ lq.fc[t]
        Qx = lq.lx[t] + A.T @ Vx  # (3.9)
        Qu = lq.lu[t] + B.T @ Vx  # (3.10)
        Qxx = lq.lxx[t] + A.T @ Vxx @ A  # (3.11)
        Quu = lq.luu[t] + B.T @ Vxx @ B  # (3.12)
        Qux = lq.lux[t] + B.T @ Vxx @ A  # (3.13)
        if lq.second_order:  # DDP keeps the V_x' f_.. terms of 3.11-3.13
            Qxx = Qxx + np.einsum("c,cij->ij", Vx, lq.fxx[t])
            Quu = Quu + np.einsum("c,cij->ij", Vx, lq.fuu[t])
            Qux = Qux + np.einsum("c,cij->ij", Vx, lq.fux[t])
        Quu = 0.5 * (Quu + Quu.T)
        Quu_all[t] = Quu
        if not (np.all(np.isfinite(Qu)) and np.all(np.isfinite(Quu))
                and np.all(np.isfinite(Qux))):
            return BackwardResult(K, k, dV, t, n_clamped, Quu_all)
        H = _regularized(Quu, lam)  # (3.3)
        if mode == "boxqp":
            # (3.14) under limits: k = argmin 1/2 du'H du + Qu'du on the box; K on free dims
            kt, free = box_qp_reference(H, Qu, low - lq.u_ref[t], high - lq.u_ref[t], kw[t])
            n_clamped += int(np.sum(~free))
            Kt = np.zeros((m, n))
            if free.any():
                Kt[free] = -np.linalg.solve(H[np.ix_(free, free)], Qux[free])  # (3.15)
        else:
            kt = -np.linalg.solve(H, Qu)  # (3.14), open-loop term k
            Kt = -np.linalg.solve(H, Qux)  # feedback term K
        # expected change and value update for arbitrary (K, k) (3.15-3.17; Tassa eq. 11)
        dV += np.array([kt @ Qu, 0.5 * kt @ Quu @ kt])  # (3.15)
        Vx = Qx + Kt.T @ Quu @ kt + Kt.T @ Qu + Qux.T @ kt  # (3.16)
        Vxx = Qxx + Kt.T @ Quu @ Kt + Kt.T @ Qux + Qux.T @ Kt  # (3.17)
        Vxx = 0.5 * (Vxx + Vxx.T)
        K[t], k[t] = Kt, kt
    return BackwardResult(K, k, dV, _gains_fail_t(K, k, dV, -1), n_clamped, Quu_all)
