"""The linear-quadratic regulator family (thesis chapter 2).

Plain functions on numpy arrays, one per setting of chapter 2:

==================================  =============================================  ==========
function                            problem                                        thesis
==================================  =============================================  ==========
:func:`finite_horizon_lqr`          discrete, finite horizon (Algorithm 1)         2.1.1
:func:`value_iteration_lqr`         discrete, infinite horizon, by value iteration 2.1.2.1
:func:`infinite_horizon_lqr`        discrete, infinite horizon, direct DARE solve  2.1.2
:func:`continuous_finite_lqr`       continuous, finite horizon (Riccati ODE)       2.1.3
:func:`continuous_infinite_lqr`     continuous, infinite horizon (CARE)            2.1.4
:func:`affine_lqr`                  x' = A x + B u + c, by z = [x; 1]              2.2.1
:func:`stochastic_lqr`              x' = A x + B u + w, w ~ N(0, W)                2.2.2
:func:`time_varying_lqr`            A_t, B_t, Q_t, R_t                             2.2.3
:func:`track_state_lqr`             hold a nonlinear system at a fixed point       2.2.4
:func:`track_trajectory_lqr`        follow a trajectory of a nonlinear system      2.2.5
:func:`iterative_lq`                iterative LQ approximation, general problem    2.2.6
==================================  =============================================  ==========

Conventions (those of the thesis, Algorithm 1):

* cost ``J = sum_t (x_t^T Q x_t + u_t^T R u_t) + x_N^T Q_N x_N`` -- no factor 1/2;
* gains carry the minus sign: the policy is ``u = K x``;
* everything is returned in **forward time order**: ``K[t]`` is applied at time step ``t`` and
  ``P[t]`` is the cost-to-go matrix at time ``t`` (``P[N] = Q_N``). The thesis indexes by
  steps-to-go instead: its ``K_i``, ``P_i`` are ``K[N - i]``, ``P[N - i]`` here.

Shapes follow the project: states ``(..., n)``, controls ``(..., m)``, time leads in sequences
(``A`` of an LTV system is ``(N, n, n)``, gains ``(N, m, n)``). Units are those of the system
the matrices describe; time is in steps for discrete problems and in seconds for continuous ones.

Example
-------
Regulate a discretised double integrator, finite and infinite horizon:

>>> import numpy as np
>>> from gpslab.algos.lqr import finite_horizon_lqr, infinite_horizon_lqr
>>> dt = 0.1
>>> A = np.array([[1.0, dt], [0.0, 1.0]]); B = np.array([[0.5 * dt**2], [dt]])
>>> Q, R = np.eye(2), np.array([[0.1]])
>>> fin = finite_horizon_lqr(A, B, Q, R, Q_N=Q, N=200)
>>> inf = infinite_horizon_lqr(A, B, Q, R)
>>> fin.K.shape, fin.P.shape
((200, 1, 2), (201, 2, 2))
>>> bool(np.allclose(fin.K[0], inf.K, atol=1e-8))   # far from the end: the stationary gain
True
>>> x = np.array([1.0, 0.0])
>>> for t in range(200):
...     x = A @ x + B @ (fin.K[t] @ x)
>>> bool(np.linalg.norm(x) < 1e-3)
True
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from scipy.integrate import solve_ivp

from gpslab.costs import Cost
from gpslab.simulator import fd_jacobians
from gpslab.validation import as_array, check_horizon, check_pd, check_positive, check_psd

__all__ = [
    "AffineLQRResult",
    "ContinuousLQRResult",
    "FiniteLQRResult",
    "IterativeLQResult",
    "LQRConvergenceError",
    "LinearizationWarning",
    "StateTrackingPolicy",
    "SteadyStateLQR",
    "StochasticLQRResult",
    "TrajectoryTrackingPolicy",
    "affine_lqr",
    "continuous_finite_lqr",
    "continuous_infinite_lqr",
    "finite_horizon_lqr",
    "infinite_horizon_lqr",
    "is_detectable",
    "is_stabilizable",
    "iterative_lq",
    "stochastic_lqr",
    "time_varying_lqr",
    "track_state_lqr",
    "track_trajectory_lqr",
    "value_iteration_lqr",
]

StateDifference = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------------------------
# Results, warnings, errors
# ---------------------------------------------------------------------------------------------
class LinearizationWarning(UserWarning):
    """A linearisation is used away from where it is valid (e.g. an infeasible trajectory)."""


class LQRConvergenceError(RuntimeError):
    """An iterative Riccati solve did not converge within its iteration budget."""


class FiniteLQRResult(NamedTuple):
    """Finite-horizon discrete LQR solution, forward time order.

    K : (N, m, n)   gain applied at step t: ``u_t = K[t] x_t``.
    P : (N+1, n, n) cost-to-go at step t: ``V_t(x) = x^T P[t] x``; ``P[N] = Q_N``.
    """

    K: np.ndarray
    P: np.ndarray


class StochasticLQRResult(NamedTuple):
    """Finite-horizon LQR with additive Gaussian noise (thesis 2.2.2), forward time order.

    K : (N, m, n)   gains (identical to the noise-free problem).
    P : (N+1, n, n) quadratic part of the cost-to-go; ``P[N] = Q_N``.
    kappa : (N+1,)  constant part; ``kappa[N] = 0``. Expected cost-to-go from x at step t is
                    ``x^T P[t] x + kappa[t]``.
    """

    K: np.ndarray
    P: np.ndarray
    kappa: np.ndarray


class AffineLQRResult(NamedTuple):
    """Finite-horizon LQR of an affine system via ``z = [x; 1]`` (thesis 2.2.1).

    K_z : (N, m, n+1)     gain on the augmented state: ``u_t = K_z[t] @ [x_t; 1]``.
    P_z : (N+1, n+1, n+1) cost-to-go on the augmented state: ``V_t(x) = z^T P_z[t] z``.
    K : (N, m, n), k : (N, m)  the same policy split as ``u_t = K[t] x_t + k[t]``.
    """

    K_z: np.ndarray
    P_z: np.ndarray
    K: np.ndarray
    k: np.ndarray


class SteadyStateLQR(NamedTuple):
    """Infinite-horizon LQR solution (discrete or continuous).

    K : (m, n)  stationary gain, ``u = K x``.
    P : (n, n)  stabilising Riccati solution: ``V(x) = x^T P x``.
    n_iter : int  iterations taken (0 for a direct Riccati solve).
    """

    K: np.ndarray
    P: np.ndarray
    n_iter: int = 0


class ContinuousLQRResult(NamedTuple):
    """Finite-horizon continuous LQR, on a time grid in increasing order.

    t : (M,) seconds, from 0 to T.   P : (M, n, n) with ``P[-1] = Q_f``.
    K : (M, m, n) with ``u(t) = K(t) x(t)``, ``K(t) = -R^-1 B^T P(t)``.
    """

    t: np.ndarray
    P: np.ndarray
    K: np.ndarray


class IterativeLQResult(NamedTuple):
    """Result of :func:`iterative_lq`.

    x : (N+1, n), u : (N, m)  the last executed trajectory.
    K : (N, m, n)  feedback gains of the last LQ backup; ``u_t + K[t] (x - x[t])`` is the
                   policy that produced the trajectory, re-centred on it.
    costs : (n_iter + 1,)  true cost of the trajectory executed at each iteration (index 0:
                   the initial controls).
    converged : bool  whether the relative cost change fell below ``tol``.
    """

    x: np.ndarray
    u: np.ndarray
    K: np.ndarray
    costs: np.ndarray
    converged: bool


# ---------------------------------------------------------------------------------------------
# Argument checks
# ---------------------------------------------------------------------------------------------
def _square(name: str, value, n: int | None = None) -> np.ndarray:
    M = as_array(name, value, ndim=2)
    if M.shape[0] != M.shape[1] or (n is not None and M.shape[0] != n):
        want = f"({n}, {n})" if n is not None else "square"
        raise ValueError(f"{name} must have shape {want}, got {M.shape}")
    return M


def _system(A, B) -> tuple[np.ndarray, np.ndarray, int, int]:
    A = _square("A", A)
    n = A.shape[0]
    B = as_array("B", B, shape=(n, None))
    return A, B, n, B.shape[1]


def _weights(Q, R, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    Q = check_psd("Q", as_array("Q", Q, shape=(n, n)))
    R = check_pd("R", as_array("R", R, shape=(m, m)))
    return Q, R


def _sequence(name: str, value, N: int, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` of shape ``shape`` (constant) or ``(N, *shape)``; returned as (N, *shape)."""
    arr = as_array(name, value)
    if arr.shape == shape:
        return np.broadcast_to(arr, (N, *shape)).copy()
    if arr.shape == (N, *shape):
        return arr
    want = ", ".join(map(str, shape))
    raise ValueError(f"{name} must have shape ({want}) or ({N}, {want}), got {arr.shape}")


# ---------------------------------------------------------------------------------------------
# The Riccati backup, shared by every discrete finite-horizon problem
# ---------------------------------------------------------------------------------------------
def _riccati(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Q_N: np.ndarray,
             S: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Backward Riccati recursion of Algorithm 1 / 2.2.3, with an optional cross term.

    Stage cost ``x^T Q_t x + u^T R_t u + 2 u^T S_t x``; A (N,n,n), B (N,n,m), Q (N,n,n),
    R (N,m,m), S (N,m,n), Q_N (n,n). Returns K (N,m,n), P (N+1,n,n) in forward time order.
    """
    N, n, _ = A.shape
    m = B.shape[2]
    K = np.empty((N, m, n))
    P = np.empty((N + 1, n, n))
    P[N] = Q_N
    for t in range(N - 1, -1, -1):  # the recursion is inherently sequential
        Pn = P[t + 1]
        BtP = B[t].T @ Pn
        G = BtP @ A[t] if S is None else BtP @ A[t] + S[t]
        try:
            K[t] = -np.linalg.solve(R[t] + BtP @ B[t], G)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"R_t + B_t^T P_(t+1) B_t is singular at t={t}") from exc
        Acl = A[t] + B[t] @ K[t]
        # Joseph form (thesis line 4): a sum of PSD terms, so P stays PSD under round-off
        Pt = Q[t] + K[t].T @ R[t] @ K[t] + Acl.T @ Pn @ Acl
        if S is not None:
            Pt += K[t].T @ S[t] + S[t].T @ K[t]
        P[t] = 0.5 * (Pt + Pt.T)
    return K, P


def _augment(A: np.ndarray, B: np.ndarray, c: np.ndarray, Q: np.ndarray, Q_N: np.ndarray,
             q: np.ndarray | None = None, q_N: np.ndarray | None = None):
    """Augmented system of 2.2.1 for z = [x; 1]: A_z = [[A, c], [0, 1]], B_z = [[B], [0]].

    Optional linear cost terms ``2 q_t^T x`` enter as the off-diagonal block of Q_z.
    """
    N, n, _ = A.shape
    m = B.shape[2]
    Az = np.zeros((N, n + 1, n + 1))
    Az[:, :n, :n] = A
    Az[:, :n, n] = c
    Az[:, n, n] = 1.0
    Bz = np.zeros((N, n + 1, m))
    Bz[:, :n] = B
    Qz = np.zeros((N, n + 1, n + 1))
    Qz[:, :n, :n] = Q
    QNz = np.zeros((n + 1, n + 1))
    QNz[:n, :n] = Q_N
    if q is not None:
        Qz[:, :n, n] = Qz[:, n, :n] = q
    if q_N is not None:
        QNz[:n, n] = QNz[n, :n] = q_N
    return Az, Bz, Qz, QNz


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
# 2.1.2 / 2.1.4 Infinite horizon
# ---------------------------------------------------------------------------------------------
def _pbh_bad_modes(A: np.ndarray, B: np.ndarray, continuous: bool, tol: float) -> np.ndarray:
    """Eigenvalues of A that are unstable (|lambda| >= 1, or Re >= 0) and uncontrollable by B."""
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    unstable = lam.real >= -tol if continuous else np.abs(lam) >= 1.0 - tol
    lam = lam[unstable]
    if lam.size == 0:
        return lam
    # PBH: rank [A - lambda I, B] < n, for all such eigenvalues in one batched SVD
    M = np.concatenate([A[None] - lam[:, None, None] * np.eye(n), np.broadcast_to(
        B.astype(complex), (lam.size, *B.shape))], axis=2)
    smin = np.linalg.svd(M, compute_uv=False)[:, n - 1]
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)) if B.size else 0.0)
    return lam[smin <= tol * scale]


def is_stabilizable(A, B, *, continuous: bool = False, tol: float = 1e-8) -> bool:
    """PBH test: every mode of A with |lambda| >= 1 (discrete) or Re lambda >= 0 (continuous)
    is controllable from B. A (n, n), B (n, m); ``tol`` is relative to the size of (A, B)."""
    A, B, _, _ = _system(A, B)
    return _pbh_bad_modes(A, B, continuous, tol).size == 0


def is_detectable(Q, A, *, continuous: bool = False, tol: float = 1e-8) -> bool:
    """PBH test: every unstable mode of A is seen by the state cost Q (n, n) PSD.

    Uses ``rank [A - lambda I; Q] = n`` (Q and its square root C, Q = C^T C, share a null
    space), i.e. stabilisability of the dual pair (A^T, Q).
    """
    A = _square("A", A)
    Q = check_psd("Q", as_array("Q", Q, shape=A.shape))
    return _pbh_bad_modes(A.T, Q, continuous, tol).size == 0


def _check_pbh(A, B, Q, continuous: bool) -> None:
    """Raise ``ValueError`` unless (A, B) is stabilisable and (Q, A) detectable."""
    region = "Re(lambda) >= 0" if continuous else "|lambda| >= 1"
    bad = _pbh_bad_modes(A, B, continuous, 1e-8)
    if bad.size:
        raise ValueError(f"(A, B) is not stabilisable: eigenvalue(s) {np.round(bad, 6)} of A "
                         f"with {region} are uncontrollable (PBH test)")
    bad = _pbh_bad_modes(A.T, Q, continuous, 1e-8)
    if bad.size:
        raise ValueError(f"(Q, A) is not detectable: eigenvalue(s) {np.round(bad, 6)} of A "
                         f"with {region} are not penalised by Q (PBH test)")


def _check_infinite(A, B, Q, R, continuous: bool):
    A, B, n, m = _system(A, B)
    Q, R = _weights(Q, R, n, m)
    _check_pbh(A, B, Q, continuous)
    return A, B, Q, R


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
        Stop when ``max |P_new - P| <= tol * max(1, max |P_new|)``.
    max_iter : int
        Raises :class:`LQRConvergenceError` when reached without convergence.

    Returns
    -------
    SteadyStateLQR with ``K`` (m, n), ``P`` (n, n) and ``n_iter``, the iterations to convergence.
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
        step = float(np.max(np.abs(P_new - P)))
        P = P_new
        if step <= tol * max(1.0, float(np.max(np.abs(P)))):
            return SteadyStateLQR(_dare_gain(A, B, R, P), P, it)
    raise LQRConvergenceError(
        f"value iteration did not converge in max_iter={max_iter} iterations "
        f"(last change {step:.3g}, tol={tol:.3g})")


def infinite_horizon_lqr(A, B, Q, R) -> SteadyStateLQR:
    """Infinite-horizon discrete LQR by a direct DARE solve (thesis 2.1.2).

    ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q`` (``scipy.linalg.solve_discrete_are``),
    ``K = -(R + B^T P B)^-1 B^T P A``, policy ``u = K x``, ``V(x) = x^T P x``.
    A (n, n), B (n, m), Q (n, n) PSD, R (m, m) PD; raises ``ValueError`` unless (A, B) is
    stabilisable and (Q, A) detectable. Returns :class:`SteadyStateLQR` (``n_iter = 0``).
    """
    A, B, Q, R = _check_infinite(A, B, Q, R, continuous=False)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    return SteadyStateLQR(_dare_gain(A, B, R, P), P, 0)


# ---------------------------------------------------------------------------------------------
# 2.1.3 / 2.1.4 Continuous time
# ---------------------------------------------------------------------------------------------
def continuous_finite_lqr(A, B, Q, R, Q_f, T: float, *, t_eval=None, num: int = 201,
                          method: str = "DOP853", rtol: float = 1e-10,
                          atol: float = 1e-12) -> ContinuousLQRResult:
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
    method, rtol, atol : passed to ``solve_ivp``.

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
    return ContinuousLQRResult(t_eval.copy(), P, K)


def continuous_infinite_lqr(A, B, Q, R) -> SteadyStateLQR:
    """Infinite-horizon continuous LQR (thesis 2.1.4) by a direct CARE solve.

    ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (``scipy.linalg.solve_continuous_are``),
    ``K = -R^-1 B^T P`` (the thesis again prints the discrete gain there), ``u = K x``.
    A (n, n), B (n, m), Q (n, n) PSD, R (m, m) PD; raises ``ValueError`` unless (A, B) is
    stabilisable and (Q, A) detectable (PBH on eigenvalues with Re >= 0).
    """
    A, B, Q, R = _check_infinite(A, B, Q, R, continuous=True)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    return SteadyStateLQR(-np.linalg.solve(R, B.T @ P), P, 0)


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


# ---------------------------------------------------------------------------------------------
# Nonlinear systems (2.2.4 - 2.2.6)
# ---------------------------------------------------------------------------------------------
def _resolve_dynamics(dynamics, state_difference) -> tuple[Callable, StateDifference | None]:
    """A batched step function and the state difference to use with it."""
    if hasattr(dynamics, "step_state"):
        return dynamics.step_state, state_difference or getattr(dynamics, "state_difference",
                                                                None)
    if callable(dynamics):
        return dynamics, state_difference
    raise TypeError("dynamics must be a batched step function f(x (B, n), u (B, m)) -> (B, n) "
                    f"or an object with step_state, got {type(dynamics).__name__}")


def _difference(diff: StateDifference | None, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a - b if diff is None else np.asarray(diff(a, b), dtype=float)


def _step(step: Callable, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = np.asarray(step(x, u), dtype=float)
    if out.shape != x.shape:
        raise ValueError(f"dynamics returned shape {out.shape} for states of shape {x.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError("dynamics returned non-finite states")
    return out


@dataclass(frozen=True, eq=False)
class StateTrackingPolicy:
    """``u = u* + K (x - x*)``, the state-tracking LQR policy of thesis eq. 2.28.

    K (m, n); x_star (n,); u_star (m,); P (n, n) the deviation cost-to-go; A (n, n), B (n, m)
    the linearisation at (x*, u*); ``state_difference(a, b) -> a - b`` wraps angles when given.
    Call with x (..., n) to get u (..., m).
    """

    K: np.ndarray
    x_star: np.ndarray
    u_star: np.ndarray
    P: np.ndarray
    A: np.ndarray
    B: np.ndarray
    state_difference: StateDifference | None = None

    def __call__(self, x) -> np.ndarray:
        x = as_array("x", x)
        if x.shape[-1:] != self.x_star.shape:
            raise ValueError(f"x must have shape (..., {self.x_star.size}), got {x.shape}")
        dx = _difference(self.state_difference, x, np.broadcast_to(self.x_star, x.shape))
        return self.u_star + dx @ self.K.T


def track_state_lqr(dynamics, x_star, u_star, Q, R, *, state_difference=None,
                    fixed_point_tol: float = 1e-6, fd_eps: float = 1e-5) -> StateTrackingPolicy:
    """Hold a nonlinear discrete system at a fixed point with LQR (thesis 2.2.4).

    Linearises ``x_{t+1} = f(x_t, u_t)`` at (x*, u*) by central finite differences
    (:func:`gpslab.simulator.fd_jacobians`), solves the infinite-horizon DARE for the deviation
    ``z = x - x*``, ``v = u - u*`` with cost ``z^T Q z + v^T R v`` and returns the policy
    ``u = u* + K (x - x*)``. The thesis writes a time-indexed ``K_t``; holding a state has no
    end time, so the stationary gain is used.

    Parameters
    ----------
    dynamics : callable or Simulator
        Batched step ``f(x (B, n), u (B, m)) -> (B, n)``, or any object with ``step_state``
        (and optionally ``state_difference``, used so that angle errors wrap).
    x_star : (n,), u_star : (m,)
        Target; must satisfy ``f(x*, u*) = x*`` to within ``fixed_point_tol`` (max-norm of
        the state difference), else ``ValueError`` reporting the residual.
    Q : (n, n) PSD, R : (m, m) PD  deviation-cost weights (per step).
    state_difference : callable (a, b) -> a - b, optional  overrides the simulator's.
    fd_eps : float  finite-difference step.
    """
    step, diff = _resolve_dynamics(dynamics, state_difference)
    x_star = as_array("x_star", x_star, ndim=1)
    u_star = as_array("u_star", u_star, ndim=1)
    fixed_point_tol = check_positive("fixed_point_tol", fixed_point_tol, allow_zero=True)
    residual = _difference(diff, _step(step, x_star[None], u_star[None])[0], x_star)
    if np.max(np.abs(residual)) > fixed_point_tol:
        raise ValueError(f"x_star is not a fixed point for u_star: f(x*, u*) - x* = {residual} "
                         f"(max {np.max(np.abs(residual)):.3g} > fixed_point_tol="
                         f"{fixed_point_tol:.3g}); u_star does not hold the system at x_star")
    A, B = fd_jacobians(step, x_star[None], u_star[None], eps=fd_eps, diff=diff)
    sol = infinite_horizon_lqr(A[0], B[0], Q, R)
    return StateTrackingPolicy(sol.K, x_star.copy(), u_star.copy(), sol.P, A[0], B[0], diff)


@dataclass(frozen=True, eq=False)
class TrajectoryTrackingPolicy:
    """``u_t = u*_t + k_t + K_t (x - x*_t)``, the time-varying tracking policy (2.2.5).

    K (N, m, n); k (N, m) feed-forward correcting the defects (zero for a feasible
    trajectory); x_star (N+1, n); u_star (N, m); P_z (N+1, n+1, n+1) cost-to-go of the
    augmented deviation ``[x - x*_t; 1]``; defects (N, n) ``f(x*_t, u*_t) - x*_{t+1}``.
    Call as ``policy(x, t)`` with x (..., n) and integer step t (scalar or broadcastable).
    """

    K: np.ndarray
    k: np.ndarray
    x_star: np.ndarray
    u_star: np.ndarray
    P_z: np.ndarray
    defects: np.ndarray
    state_difference: StateDifference | None = None

    @property
    def horizon(self) -> int:
        """N, the number of control steps."""
        return self.K.shape[0]

    def __call__(self, x, t) -> np.ndarray:
        x = as_array("x", x)
        t = np.asarray(t)
        if not np.issubdtype(t.dtype, np.integer) or np.any(t < 0) or np.any(t >= self.horizon):
            raise ValueError(f"t must be integer step(s) in [0, {self.horizon}), got {t}")
        if x.shape[-1] != self.x_star.shape[1]:
            raise ValueError(f"x must have shape (..., {self.x_star.shape[1]}), got {x.shape}")
        xs = self.x_star[t]
        dx = _difference(self.state_difference, x, np.broadcast_to(xs, np.broadcast_shapes(
            x.shape, xs.shape)))
        return self.u_star[t] + self.k[t] + (self.K[t] @ dx[..., None])[..., 0]


def track_trajectory_lqr(dynamics, x_star, u_star, Q, R, Q_N=None, *, state_difference=None,
                         defect_tol: float = 1e-6, fd_eps: float = 1e-5
                         ) -> TrajectoryTrackingPolicy:
    """Time-varying LQR (TVLQR) tracking a trajectory of a nonlinear system (thesis 2.2.5).

    Linearises ``f`` along ``(x*_t, u*_t)`` (one batched finite-difference call), and solves the
    LTV problem in the deviations ``z_t = x_t - x*_t``, ``v_t = u_t - u*_t`` with cost
    ``sum_t z_t^T Q_t z_t + v_t^T R_t v_t + z_N^T Q_N z_N``.

    As the thesis remarks, the trajectory need not be feasible. The deviation dynamics are then
    affine, ``z_{t+1} = A_t z_t + B_t v_t + c_t`` with the defect
    ``c_t = f(x*_t, u*_t) - x*_{t+1}``, and are solved by the augmentation of 2.2.1, so the
    feed-forward ``k_t`` still drives the system toward the trajectory. The linearisation is
    then taken where the system will not be, so a :class:`LinearizationWarning` is emitted
    when ``max |c_t| > defect_tol``.

    Parameters
    ----------
    dynamics : callable or Simulator  (see :func:`track_state_lqr`).
    x_star : (N+1, n), u_star : (N, m)  the nominal trajectory.
    Q : (n, n) or (N, n, n) PSD, R : (m, m) or (N, m, m) PD, Q_N : (n, n) PSD (default: Q,
        or Q[-1] when Q is time-varying).
    state_difference, fd_eps : see :func:`track_state_lqr`.

    Returns
    -------
    TrajectoryTrackingPolicy, ``u_t = u*_t + k_t + K_t (x - x*_t)``.
    """
    step, diff = _resolve_dynamics(dynamics, state_difference)
    x_star = as_array("x_star", x_star, ndim=2)
    N1, n = x_star.shape
    N = check_horizon("len(x_star) - 1", N1 - 1)
    u_star = as_array("u_star", u_star, shape=(N, None))
    m = u_star.shape[1]
    Q = check_psd("Q", _sequence("Q", Q, N, (n, n)))
    R = check_pd("R", _sequence("R", R, N, (m, m)))
    Q_N = Q[-1] if Q_N is None else check_psd("Q_N", as_array("Q_N", Q_N, shape=(n, n)))
    defect_tol = check_positive("defect_tol", defect_tol, allow_zero=True)

    defects = _difference(diff, _step(step, x_star[:-1], u_star), x_star[1:])
    worst = float(np.max(np.abs(defects)))
    if worst > defect_tol:
        t_bad = int(np.argmax(np.max(np.abs(defects), axis=1)))
        warnings.warn(
            f"the trajectory is infeasible: max |f(x*_t, u*_t) - x*_(t+1)| = {worst:.3g} at "
            f"t={t_bad} (defect_tol={defect_tol:.3g}); the linearisation is not valid around "
            "the states actually visited (thesis 2.2.5). The defects are included as affine "
            "terms, so the policy still drives toward the trajectory.",
            LinearizationWarning, stacklevel=2)
    A, B = fd_jacobians(step, x_star[:-1], u_star, eps=fd_eps, diff=diff)
    Az, Bz, Qz, QNz = _augment(A, B, defects, Q, Q_N)
    Kz, Pz = _riccati(Az, Bz, Qz, R, QNz)
    return TrajectoryTrackingPolicy(Kz[:, :, :n].copy(), Kz[:, :, n].copy(), x_star.copy(),
                                    u_star.copy(), Pz, defects, diff)


def _convexify(M: np.ndarray, floor: float) -> np.ndarray:
    """Add ``s_t I`` to each M_t (T, d, d), the least s_t >= 0 making its eigenvalues >= floor.

    The thesis's remedy for a non-convex cost (2.2.6): raise the penalty on deviations until
    the quadratic model is positive definite.
    """
    lam_min = np.linalg.eigvalsh(M)[:, 0]
    shift = np.maximum(0.0, floor - lam_min)
    return M + shift[:, None, None] * np.eye(M.shape[-1])


def iterative_lq(dynamics, x0, u_init, cost: Cost, *, alpha: float = 0.5, max_iter: int = 100,
                 tol: float = 1e-8, state_difference=None, fd_eps: float = 1e-5,
                 min_eig: float = 1e-6) -> IterativeLQResult:
    """The general iterative LQ scheme of thesis 2.2.6.

    Repeats: (1) execute the current policy from ``x0``; (2) linearise the dynamics
    (:func:`gpslab.simulator.fd_jacobians`) and take the second-order expansion of the cost
    (``cost.running_derivatives`` / ``terminal_derivatives``) around the executed trajectory;
    (3) solve the resulting LTV LQ problem in the deviations ``dx = x - x^(i)``,
    ``du = u - u^(i)`` (linear cost terms by the augmentation of 2.2.1), giving
    ``u_t = u_t^(i) + k_t + K_t (x_t - x_t^(i))``; until the cost stops changing.

    The proximity term: the thesis replaces the cost by
    ``(1 - alpha) J + alpha (||x_t - x_t^(i)||^2 + ||u_t - u_t^(i)||^2)``, summed over all t
    (terminal state included), so each LQ step stays near the points where its approximation
    was taken; alpha = 0 is the plain scheme, alpha -> 1 takes ever smaller steps. The
    proximity term vanishes with its gradient at a fixed point, so fixed points are those of
    the original problem. Where the expanded cost is still not convex, the penalty on each
    step's deviations is raised further (the thesis's last remark) until its quadratic model
    ``[[Q_t, S_t^T], [S_t, R_t]]`` has eigenvalues >= ``min_eig``. Note that the proximity
    term is in squared state/control units while J is in cost units: choose alpha with the
    cost's scale in mind (a cost with small curvature needs a small alpha to move at all).
    There is no line search or regularisation schedule (see the iLQR module for those), and
    the last iterate is returned even if the cost went up.

    Parameters
    ----------
    dynamics : callable or Simulator  batched step ``f(x (B, n), u (B, m)) -> (B, n)``.
    x0 : (n,)  initial state.   u_init : (N, m)  initial (open-loop) controls, the policy pi^(0).
    cost : gpslab.costs.Cost  running ``l(x, u, t)`` and terminal ``l_N(x)`` costs.
    alpha : float in [0, 1)  proximity weight.
    max_iter : int  LQ iterations at most.   tol : float  stop when the relative cost change
        ``|J_i - J_(i-1)| <= tol * max(1, |J_(i-1)|)``.
    state_difference, fd_eps : see :func:`track_state_lqr`.

    Returns
    -------
    IterativeLQResult (trajectory, gains, per-iteration costs, converged flag).
    """
    step, diff = _resolve_dynamics(dynamics, state_difference)
    missing = [a for a in ("total", "running_derivatives", "terminal_derivatives")
               if not hasattr(cost, a)]
    if missing:
        raise TypeError(f"cost must be a gpslab.costs.Cost (missing {', '.join(missing)}), "
                        f"got {type(cost).__name__}")
    x0 = as_array("x0", x0, ndim=1)
    n = x0.size
    u = as_array("u_init", u_init, ndim=2).copy()
    N = check_horizon("len(u_init)", u.shape[0])
    m = u.shape[1]
    alpha = float(alpha)
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"alpha must be in [0, 1), got {alpha!r}")
    max_iter = check_horizon("max_iter", max_iter)
    tol = check_positive("tol", tol, allow_zero=True)
    t_idx = np.arange(N)

    def execute(x_ref, u_ref, K, k):
        """Step (1): roll the policy out; sequential by nature."""
        x = np.empty((N + 1, n))
        x[0] = x0
        u_new = np.empty((N, m))
        for t in range(N):
            dx = _difference(diff, x[t], x_ref[t]) if x_ref is not None else 0.0
            u_new[t] = u_ref[t] + (k[t] + K[t] @ dx if K is not None else 0.0)
            x[t + 1] = _step(step, x[t][None], u_new[t][None])[0]
        return x, u_new

    x, u = execute(None, u, None, None)
    costs = [float(cost.total(x, u))]
    K = np.zeros((N, m, n))
    converged = False
    I_z = np.eye(n + m)
    for _ in range(max_iter):
        # Step (2): LQ approximation around the executed trajectory. Thesis convention (no
        # 1/2): l ~ z^T Q z + v^T R v + 2 v^T S z + 2 q^T z + 2 r^T v, so every term is halved.
        A, B = fd_jacobians(step, x[:-1], u, eps=fd_eps, diff=diff)
        rd = cost.running_derivatives(x[:-1], u, t_idx)
        td = cost.terminal_derivatives(x[-1:])
        H = np.zeros((N, n + m, n + m))
        H[:, :n, :n], H[:, n:, n:] = rd.l_xx, rd.l_uu
        H[:, n:, :n] = rd.l_ux
        H[:, :n, n:] = np.swapaxes(rd.l_ux, 1, 2)
        H = _convexify(0.5 * (1 - alpha) * H + alpha * I_z, min_eig)
        QN = _convexify(0.5 * (1 - alpha) * td.l_xx + alpha * np.eye(n), min_eig)[0]
        Az, Bz, Qz, QNz = _augment(A, B, np.zeros((N, n)), H[:, :n, :n], QN,
                                   q=0.5 * (1 - alpha) * rd.l_x,
                                   q_N=0.5 * (1 - alpha) * td.l_x[0])
        Sz = np.concatenate([H[:, n:, :n], 0.5 * (1 - alpha) * rd.l_u[:, :, None]], axis=2)
        # Step (3): LTV LQR backup on the deviations
        Kz, _ = _riccati(Az, Bz, Qz, H[:, n:, n:], QNz, S=Sz)
        K = Kz[:, :, :n]
        x, u = execute(x, u, K, Kz[:, :, n])
        costs.append(float(cost.total(x, u)))
        if abs(costs[-1] - costs[-2]) <= tol * max(1.0, abs(costs[-2])):
            converged = True
            break
    return IterativeLQResult(x, u, K.copy(), np.asarray(costs), converged)
