"""Discrete-time LQR (thesis 2.1.1, 2.1.2, 2.2.1-2.2.3): finite and infinite horizon, affine,
stochastic and time-varying systems. Conventions: see the package docstring.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from gpslab.algos.lqr.results import (
    AffineLQRResult,
    FiniteLQRResult,
    LQRConvergenceError,
    SteadyStateLQR,
    StochasticLQRResult,
)
from gpslab.algos.lqr.riccati import (
    _augment,
    _check_infinite,
    _check_pbh,
    _check_solution,
    _equilibrate_inputs,
    _riccati,
    _sequence,
    _system,
    _weights,
)
from gpslab.validation import as_array, check_horizon, check_pd, check_positive, check_psd

__all__ = [
    "affine_lqr",
    "finite_horizon_lqr",
    "infinite_horizon_lqr",
    "stochastic_lqr",
    "time_varying_lqr",
    "value_iteration_lqr",
]


# ---------------------------------------------------------------------------------------------
# 2.1.1 Finite-horizon discrete
# ---------------------------------------------------------------------------------------------
def finite_horizon_lqr(A, B, Q, R, Q_N, N: int) -> FiniteLQRResult:
    """Finite-horizon discrete LQR, Algorithm 1 (thesis 2.1.1).

    Minimises ``sum_{t<N} (x_t^T Q x_t + u_t^T R u_t) + x_N^T Q_N x_N`` subject to
    ``x_{t+1} = A x_t + B u_t``.

    Parameters
    ----------
    A : (n, n), B : (n, m)  dynamics.
    Q : (n, n) symmetric PSD, R : (m, m) symmetric PD, Q_N : (n, n) symmetric PSD  weights.
    N : int >= 1  horizon in steps.

    Returns
    -------
    FiniteLQRResult
        ``K`` (N, m, n) with ``u_t = K[t] x_t`` and ``P`` (N+1, n, n) with
        ``V_t(x) = x^T P[t] x`` and ``P[N] = Q_N``, in forward time order. The thesis's
        steps-to-go indices map as ``K_i = K[N - i]``, ``P_i = P[N - i]``.
    """
    A, B, n, m = _system(A, B)
    Q, R = _weights(Q, R, n, m)
    Q_N = check_psd("Q_N", as_array("Q_N", Q_N, shape=(n, n)))
    N = check_horizon("N", N)

    def rep(M):
        return np.broadcast_to(M, (N, *M.shape))

    return FiniteLQRResult(*_riccati(rep(A), rep(B), rep(Q), rep(R), Q_N))


# ---------------------------------------------------------------------------------------------
# 2.1.2 Infinite horizon
# ---------------------------------------------------------------------------------------------
def _dare_gain(A, B, R, P):
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def value_iteration_lqr(A, B, Q, R, *, P0=None, tol: float = 1e-12,
                        max_iter: int = 100_000) -> SteadyStateLQR:
    """Infinite-horizon discrete LQR by value iteration (thesis 2.1.2.1).

    Iterates ``K = -(R + B^T P B)^-1 B^T P A``, ``P <- Q + K^T R K + (A + B K)^T P (A + B K)``
    to its fixed point, the stabilising solution of the DARE.

    Parameters
    ----------
    A : (n, n), B : (n, m), Q : (n, n) PSD, R : (m, m) PD
        (A, B) must be stabilisable and (Q, A) detectable (checked; ``ValueError`` otherwise).
    P0 : (n, n) symmetric PSD, optional
        Start of the iteration (default ``Q``). The thesis says "a random value"; any
        symmetric PSD start converges under the conditions above, an indefinite one need not.
    tol : float
        Stop when ``max |P_new - P| <= tol * max |P_new|`` and the gain stabilises A: relative,
        so scaling Q and R by a common factor leaves the iterations and K unchanged; and the
        stability test stops a start whose first steps barely move P (weights spanning many
        decades) from passing for converged. An ill-conditioned ``R + B^T P B`` sets a
        round-off floor on the change (~cond * eps); a ``tol`` below it ends in
        :class:`LQRConvergenceError`, whose message gives the change reached.
    max_iter : int
        Raises :class:`LQRConvergenceError` when reached without convergence.

    Returns
    -------
    SteadyStateLQR with ``K`` (m, n), ``P`` (n, n) and ``n_iter``, the iterations to convergence.
    Raises :class:`LQRConvergenceError` if P overflows or the result does not stabilise A.
    """
    A, B, n, m = _system(A, B)
    Q, R = _weights(Q, R, n, m)
    P = Q.copy() if P0 is None else check_psd("P0", as_array("P0", P0, shape=Q.shape))
    tol = check_positive("tol", tol)
    max_iter = check_horizon("max_iter", max_iter)
    _check_pbh(A, B, Q, continuous=False)
    for it in range(1, max_iter + 1):
        K = _dare_gain(A, B, R, P)
        Acl = A + B @ K
        P_new = Q + K.T @ R @ K + Acl.T @ P @ Acl
        P_new = 0.5 * (P_new + P_new.T)
        if not np.all(np.isfinite(P_new)):
            raise LQRConvergenceError(f"value iteration diverged (P overflowed float64) at "
                                      f"iteration {it}")
        scale = float(np.max(np.abs(P_new)))
        step = float(np.max(np.abs(P_new - P)))
        rel = step / scale if scale > 0 else 0.0
        P = P_new
        if rel <= tol:
            K = _dare_gain(A, B, R, P)
            if _spectral_radius(A + B @ K) < 1.0:
                _check_solution(A, B, K, P, False, "value iteration")
                return SteadyStateLQR(K, P, it)
    raise LQRConvergenceError(
        f"value iteration did not converge in max_iter={max_iter} iterations "
        f"(last relative change {rel:.3g}, tol={tol:.3g})")


def _dare_residual(A, B, Q, R, P) -> float:
    """``max |Q + A^T P (A + B K) - P| / max |P|`` with K the gain of P (0 for P = 0)."""
    res = Q + A.T @ P @ (A + B @ _dare_gain(A, B, R, P)) - P
    scale = float(np.max(np.abs(P)))
    return float(np.max(np.abs(res))) / scale if scale > 0 else float(np.max(np.abs(res)))


def _refine_dare(A, B, Q, R, P, steps: int = 2) -> np.ndarray:
    """Polish a DARE solution by Newton (Hewer) steps, each kept only if it lowers the residual.

    A Hewer step evaluates the gain K of P exactly, ``P' = (A+BK)^T P' (A+BK) + Q + K^T R K``
    (a Lyapunov solve). scipy's pencil solver loses accuracy when Q and R differ by many
    decades (measured: 1e-4 relative error in P for Q/R ~ 1e-12 in one dimension, where
    one step brings it to 1e-8 and two to round-off)."""
    res = _dare_residual(A, B, Q, R, P)
    for _ in range(steps):
        if res == 0.0:
            break
        K = _dare_gain(A, B, R, P)
        if _spectral_radius(A + B @ K) >= 1.0:  # the Lyapunov step needs a stabilising K
            break
        try:
            P_new = scipy.linalg.solve_discrete_lyapunov((A + B @ K).T, Q + K.T @ R @ K)
        except (np.linalg.LinAlgError, ValueError):
            break
        P_new = 0.5 * (P_new + P_new.T)
        res_new = _dare_residual(A, B, Q, R, P_new) if np.all(np.isfinite(P_new)) else np.inf
        if not res_new < res:
            break
        P, res = P_new, res_new
    return P


def _spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def infinite_horizon_lqr(A, B, Q, R) -> SteadyStateLQR:
    """Infinite-horizon discrete LQR by a direct DARE solve (thesis 2.1.2).

    ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q`` (``scipy.linalg.solve_discrete_are``),
    ``K = -(R + B^T P B)^-1 B^T P A``, policy ``u = K x``, ``V(x) = x^T P x``.
    A (n, n), B (n, m), Q (n, n) PSD, R (m, m) PD; raises ``ValueError`` unless (A, B) is
    stabilisable and (Q, A) detectable. The inputs are rescaled to unit diag(R) for the solve
    (an exact change of units) and scipy's P is polished by Newton steps (``_refine_dare``).
    Returns :class:`SteadyStateLQR` (``n_iter = 0``); raises :class:`LQRConvergenceError`
    when no finite stabilising solution is found.
    """
    A, B, Q, R = _check_infinite(A, B, Q, R, continuous=False)
    Bv, Rv, d = _equilibrate_inputs(B, R)  # an exact change of input units (P unchanged)
    try:
        P = scipy.linalg.solve_discrete_are(A, Bv, Q, Rv)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise LQRConvergenceError(f"scipy.linalg.solve_discrete_are failed: {exc}") from exc
    P = _refine_dare(A, Bv, Q, Rv, 0.5 * (P + P.T))
    K = d[:, None] * _dare_gain(A, Bv, Rv, P)
    _check_solution(A, B, K, P, False, "scipy.linalg.solve_discrete_are")
    return SteadyStateLQR(K, P, 0)


# ---------------------------------------------------------------------------------------------
# 2.2 Extensions
# ---------------------------------------------------------------------------------------------
def affine_lqr(A, B, c, Q, R, Q_N, N: int | None = None) -> AffineLQRResult:
    """Finite-horizon LQR of an affine system ``x_{t+1} = A_t x_t + B_t u_t + c_t`` (2.2.1).

    Solved as in the thesis by augmenting the state, ``z = [x; 1]``,
    ``A_z = [[A, c], [0, 1]]``, ``B_z = [[B], [0]]``, ``Q_z = blkdiag(Q, 0)``: the policy is
    linear in z, i.e. affine in x. (The augmented pair is never stabilisable, the constant mode
    has eigenvalue 1, so there is no infinite-horizon counterpart.)

    Parameters
    ----------
    A : (n, n) or (N, n, n), B : (n, m) or (N, n, m), c : (n,) or (N, n)
        Dynamics; constant or one per step.
    Q : (n, n) or (N, n, n) PSD, R : (m, m) or (N, m, m) PD, Q_N : (n, n) PSD  weights.
    N : int, optional  horizon; required when every argument is constant.

    Returns
    -------
    AffineLQRResult: ``K_z`` (N, m, n+1), ``P_z`` (N+1, n+1, n+1), and the split policy
    ``u_t = K[t] x_t + k[t]``, ``K`` (N, m, n), ``k`` (N, m).
    """
    A_arr, B_arr, c_arr = as_array("A", A), as_array("B", B), as_array("c", c)
    lengths = {name: arr.shape[0] for name, arr, nd in
               (("A", A_arr, 3), ("B", B_arr, 3), ("c", c_arr, 2)) if arr.ndim == nd}
    if N is None:
        if not lengths:
            raise ValueError("N must be given when A, B and c are all constant")
        N = next(iter(lengths.values()))
    N = check_horizon("N", N)
    if A_arr.ndim not in (2, 3) or A_arr.shape[-1] != A_arr.shape[-2]:
        raise ValueError(f"A must have shape (n, n) or (N, n, n), got {A_arr.shape}")
    n = A_arr.shape[-1]
    if B_arr.ndim not in (2, 3):
        raise ValueError(f"B must have shape (n, m) or (N, n, m), got {B_arr.shape}")
    m = B_arr.shape[-1]
    A = _sequence("A", A_arr, N, (n, n))
    B = _sequence("B", B_arr, N, (n, m))
    c = _sequence("c", c_arr, N, (n,))
    Q = check_psd("Q", _sequence("Q", Q, N, (n, n)))
    R = check_pd("R", _sequence("R", R, N, (m, m)))
    Q_N = check_psd("Q_N", as_array("Q_N", Q_N, shape=(n, n)))
    Az, Bz, Qz, QNz = _augment(A, B, c, Q, Q_N)
    Kz, Pz = _riccati(Az, Bz, Qz, R, QNz)
    return AffineLQRResult(Kz, Pz, Kz[:, :, :n].copy(), Kz[:, :, n].copy())


def stochastic_lqr(A, B, Q, R, Q_N, W, N: int) -> StochasticLQRResult:
    """Finite-horizon LQR with additive noise ``x_{t+1} = A x_t + B u_t + w_t`` (2.2.2).

    ``w_t`` i.i.d., zero mean, covariance ``E[w_t w_t^T] = W`` (the thesis writes
    ``E[w_t^T w_t] = W``, which would be a scalar: a typo). The gains equal the noise-free
    ones (certainty equivalence); the expected cost-to-go gains a constant,
    ``kappa_i = kappa_{i-1} + Tr(W P_{i-1})`` in steps-to-go, i.e. here
    ``kappa[t] = kappa[t+1] + Tr(W P[t+1])``, ``kappa[N] = 0``.

    A (n, n), B (n, m), Q (n, n) PSD, R (m, m) PD, Q_N (n, n) PSD, W (n, n) PSD, N >= 1.
    Returns :class:`StochasticLQRResult` (``K`` (N, m, n), ``P`` (N+1, n, n), ``kappa`` (N+1,));
    the expected cost from ``x`` at step t under the optimal policy is
    ``x^T P[t] x + kappa[t]``.
    """
    A, B, n, _ = _system(A, B)
    W = check_psd("W", as_array("W", W, shape=(n, n)))
    K, P = finite_horizon_lqr(A, B, Q, R, Q_N, N)
    trace = np.einsum("ij,tji->t", W, P[1:])  # Tr(W P[t+1]) for all t at once
    kappa = np.concatenate([np.cumsum(trace[::-1])[::-1], [0.0]])
    return StochasticLQRResult(K, P, kappa)


def time_varying_lqr(A, B, Q, R, Q_N) -> FiniteLQRResult:
    """Finite-horizon LQR of a linear time-varying system (thesis 2.2.3).

    ``x_{t+1} = A_t x_t + B_t u_t``, cost ``sum_t (x_t^T Q_t x_t + u_t^T R_t u_t) +
    x_N^T Q_N x_N``. The thesis's step ``i`` (steps-to-go) uses ``A_{N-i}``, ``R_{N-i}``, ...
    which is time index ``t = N - i`` here.

    Parameters
    ----------
    A : (N, n, n), B : (N, n, m)  the horizon N is their leading dimension.
    Q : (N, n, n) or (n, n) PSD, R : (N, m, m) or (m, m) PD, Q_N : (n, n) PSD.

    Returns
    -------
    FiniteLQRResult: ``K`` (N, m, n) with ``u_t = K[t] x_t``, ``P`` (N+1, n, n), ``P[N] = Q_N``.
    """
    A = as_array("A", A, ndim=3)
    N, n, n2 = A.shape
    if n != n2:
        raise ValueError(f"A must have shape (N, n, n), got {A.shape}")
    check_horizon("A.shape[0]", N)
    B = as_array("B", B, shape=(N, n, None))
    m = B.shape[2]
    Q = check_psd("Q", _sequence("Q", Q, N, (n, n)))
    R = check_pd("R", _sequence("R", R, N, (m, m)))
    Q_N = check_psd("Q_N", as_array("Q_N", Q_N, shape=(n, n)))
    return FiniteLQRResult(*_riccati(A, B, Q, R, Q_N))
