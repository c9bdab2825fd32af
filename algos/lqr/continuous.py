"""Continuous-time LQR (thesis 2.1.3, 2.1.4): the Riccati ODE and the CARE.

Time is in seconds; ``A`` is in 1/s. Conventions (no factor 1/2, ``u = K x``): see the package
docstring.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from scipy.integrate import solve_ivp

from gpslab.algos.lqr.results import ContinuousLQRResult, LQRConvergenceError, SteadyStateLQR
from gpslab.algos.lqr.riccati import (
    _check_infinite,
    _check_solution,
    _equilibrate_inputs,
    _system,
    _weights,
)
from gpslab.validation import as_array, check_horizon, check_positive, check_psd

__all__ = ["continuous_finite_lqr", "continuous_infinite_lqr"]


# ---------------------------------------------------------------------------------------------
# 2.1.3 / 2.1.4 Continuous time
# ---------------------------------------------------------------------------------------------
def continuous_finite_lqr(A, B, Q, R, Q_f, T: float, *, t_eval=None, num: int = 201,
                          method: str = "LSODA", rtol: float = 1e-10,
                          atol: float | None = None) -> ContinuousLQRResult:
    """Finite-horizon continuous LQR (thesis 2.1.3, Algorithm 2).

    Minimises ``int_0^T (x^T Q x + u^T R u) dt + x(T)^T Q_f x(T)`` for ``x' = A x + B u`` by
    integrating the Riccati ODE ``-dP/dt = A^T P + P A - P B R^-1 B^T P + Q`` backwards from
    ``P(T) = Q_f`` with ``scipy.integrate.solve_ivp`` (in reversed time ``tau = T - t``).
    The gain is the continuous-time one, ``K(t) = -R^-1 B^T P(t)``: Algorithm 2 line 3 prints
    the discrete formula ``-(R + B^T P B)^-1 B^T P A`` there, a typo.

    Parameters
    ----------
    A : (n, n) 1/s, B : (n, m), Q : (n, n) PSD, R : (m, m) PD, Q_f : (n, n) PSD.
    T : float > 0  horizon in seconds.
    t_eval : (M,) increasing times in [0, T], optional  (default ``num`` equally spaced).
    method, rtol, atol : passed to ``solve_ivp``. The default ``"LSODA"`` switches to a stiff
        (BDF) integrator by itself: the Riccati ODE is stiff when Q / R is large (closed-loop
        rates ~ sqrt(Q / R)), where an explicit method (DOP853) needs ~1 minute at
        Q / R = 1e12 and does not finish at 1e16; LSODA takes ~0.05 s at both. ``atol``
        defaults to ``1e-12`` times the scale of P, ``max(max |Q_f|, T max |Q|)``, so that the
        accuracy does not depend on the units of the cost (scaling Q, R, Q_f by ``c`` scales P
        by ``c`` and leaves K).

    Returns
    -------
    ContinuousLQRResult with ``t`` (M,), ``P`` (M, n, n), ``K`` (M, m, n).
    """
    A, B, n, m = _system(A, B)
    Q, R = _weights(Q, R, n, m)
    Q_f = check_psd("Q_f", as_array("Q_f", Q_f, shape=(n, n)))
    T = check_positive("T", T)
    if t_eval is None:
        t_eval = np.linspace(0.0, T, check_horizon("num", num))
    t_eval = as_array("t_eval", t_eval, ndim=1)
    if t_eval.size == 0 or np.any(np.diff(t_eval) <= 0) or t_eval[0] < 0 or t_eval[-1] > T:
        raise ValueError(f"t_eval must be strictly increasing within [0, T={T}]")
    if atol is None:
        scale = max(float(np.max(np.abs(Q_f))), T * float(np.max(np.abs(Q))))
        atol = 1e-12 * (scale if scale > 0 else 1.0)
    BRB = B @ np.linalg.solve(R, B.T)

    def riccati(_tau, p):
        P = p.reshape(n, n)
        dP = A.T @ P + P @ A - P @ BRB @ P + Q
        return (0.5 * (dP + dP.T)).ravel()

    tau = T - t_eval[::-1]  # increasing reversed time
    sol = solve_ivp(riccati, (0.0, T), Q_f.ravel(), method=method, t_eval=tau,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise LQRConvergenceError(f"Riccati ODE integration failed: {sol.message}")
    P = sol.y.T.reshape(-1, n, n)[::-1]
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    K = -np.linalg.solve(R, B.T) @ P
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        raise LQRConvergenceError("Riccati ODE integration overflowed (NaN or inf in P or K)")
    return ContinuousLQRResult(t_eval.copy(), P, K)


def continuous_infinite_lqr(A, B, Q, R) -> SteadyStateLQR:
    """Infinite-horizon continuous LQR (thesis 2.1.4) by a direct CARE solve.

    ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (``scipy.linalg.solve_continuous_are``),
    ``K = -R^-1 B^T P`` (the thesis again prints the discrete gain there), ``u = K x``.
    A (n, n), B (n, m), Q (n, n) PSD, R (m, m) PD; raises ``ValueError`` unless (A, B) is
    stabilisable and (Q, A) detectable (PBH on eigenvalues with Re >= 0). The inputs are
    rescaled to unit diag(R) first (exact; see ``_equilibrate_inputs``). Raises
    :class:`LQRConvergenceError` when scipy finds no finite stabilising solution (e.g. an R
    that stays numerically singular after the rescaling).
    """
    A, B, Q, R = _check_infinite(A, B, Q, R, continuous=True)
    Bv, Rv, d = _equilibrate_inputs(B, R)
    try:
        P = scipy.linalg.solve_continuous_are(A, Bv, Q, Rv)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise LQRConvergenceError(f"scipy.linalg.solve_continuous_are failed: {exc}") from exc
    P = 0.5 * (P + P.T)
    K = d[:, None] * -np.linalg.solve(Rv, Bv.T @ P)
    _check_solution(A, B, K, P, True, "scipy.linalg.solve_continuous_are")
    return SteadyStateLQR(K, P, 0)
