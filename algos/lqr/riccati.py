"""Shared pieces of the LQR solvers: argument checks, the discrete Riccati backup, the
affine augmentation ``z = [x; 1]`` (thesis 2.2.1) and the PBH stabilisability/detectability
tests that the infinite-horizon solvers require.

The backup :func:`_riccati` is the one copy used by every discrete finite-horizon problem
(time-invariant, affine, LTV, trajectory tracking); the iterative LQ scheme of 2.2.6 uses the
shared backward pass of the iLQR family instead (:mod:`gpslab.algos.lqr.nonlinear`).
"""

from __future__ import annotations

import numpy as np

from gpslab.algos.lqr.results import LQRConvergenceError
from gpslab.validation import as_array, check_pd, check_psd

__all__ = ["is_detectable", "is_stabilizable"]

PBH_RTOL = 1e-8
"""Relative rank tolerance of the PBH tests (smallest / largest singular value of
``[A - lambda I, B]``). About sqrt(eps): the computed eigenvalues of a defective A are only
that accurate, so a smaller tolerance would miss uncontrollable Jordan blocks. What slips
through is caught afterwards by :func:`_check_solution`."""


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
def _riccati(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Q_N: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Backward Riccati recursion of Algorithm 1 / 2.2.3.

    Stage cost ``x^T Q_t x + u^T R_t u``; A (N,n,n), B (N,n,m), Q (N,n,n), R (N,m,m),
    Q_N (n,n). Returns K (N,m,n), P (N+1,n,n) in forward time order.
    """
    N, n, _ = A.shape
    m = B.shape[2]
    K = np.empty((N, m, n))
    P = np.empty((N + 1, n, n))
    P[N] = Q_N
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below
        _backup(A, B, Q, R, K, P)
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        t = max(i for i in range(N) if not (np.all(np.isfinite(P[i])) and
                                            np.all(np.isfinite(K[i]))))
        raise LQRConvergenceError(
            f"the Riccati recursion overflowed at t={t} of N={N} (cost-to-go beyond float64): "
            "the horizon is too long for the uncontrolled growth of A; shorten it or make the "
            "growing modes controllable")
    return K, P


def _backup(A, B, Q, R, K, P) -> None:
    """The backward sweep of :func:`_riccati`, filling K (N, m, n) and P[:N] in place."""
    for t in range(A.shape[0] - 1, -1, -1):  # the recursion is inherently sequential
        Pn = P[t + 1]
        BtP = B[t].T @ Pn
        G = BtP @ A[t]
        try:
            K[t] = -np.linalg.solve(R[t] + BtP @ B[t], G)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"R_t + B_t^T P_(t+1) B_t is singular at t={t}") from exc
        Acl = A[t] + B[t] @ K[t]
        # Joseph form (thesis line 4): a sum of PSD terms, so P stays PSD under round-off
        Pt = Q[t] + K[t].T @ R[t] @ K[t] + Acl.T @ Pn @ Acl
        P[t] = 0.5 * (Pt + Pt.T)


def _augment(A: np.ndarray, B: np.ndarray, c: np.ndarray, Q: np.ndarray, Q_N: np.ndarray):
    """Augmented system of 2.2.1 for z = [x; 1]: A_z = [[A, c], [0, 1]], B_z = [[B], [0]]."""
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
    return Az, Bz, Qz, QNz


# ---------------------------------------------------------------------------------------------
# PBH tests (conditions of the infinite-horizon solvers, 2.1.2 / 2.1.4)
# ---------------------------------------------------------------------------------------------
def _unit_columns(M: np.ndarray) -> np.ndarray:
    """``M`` with every nonzero column scaled to unit 2-norm (zero columns stay zero).

    Rescaling an input (a column of B) or a cost weight (a column of Q in the dual test)
    changes neither stabilisability nor detectability, so the PBH tests below see only the
    directions: B = [0, 1e-8]^T is as stabilising as [0, 1]^T, Q = 1e-8 I detects as I does.
    """
    norms = np.linalg.norm(M, axis=0)
    return M / np.where(norms > 0, norms, 1.0)


def _pbh_bad_modes(A: np.ndarray, B: np.ndarray, continuous: bool, tol: float) -> np.ndarray:
    """Eigenvalues of A that are unstable (|lambda| >= 1, or Re >= 0) and uncontrollable by B.

    PBH: a mode lambda is uncontrollable when ``[A - lambda I, B]`` loses rank; numerically,
    when its smallest singular value is ``<= tol`` times its largest, with B's columns
    normalised first (:func:`_unit_columns`). Both sides scale alike, so the verdict does not
    depend on the units of u (or the scale of Q in the dual test).
    """
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    if continuous:  # relative to the spectral radius: the time unit does not matter
        unstable = lam.real >= -tol * np.max(np.abs(lam))
    else:  # the unit circle is an absolute scale
        unstable = np.abs(lam) >= 1.0 - tol
    lam = lam[unstable]
    if lam.size == 0:
        return lam
    # one batched SVD over all such eigenvalues
    M = np.concatenate([A[None] - lam[:, None, None] * np.eye(n), np.broadcast_to(
        _unit_columns(B).astype(complex), (lam.size, *B.shape))], axis=2)
    sv = np.linalg.svd(M, compute_uv=False)
    return lam[sv[:, n - 1] <= tol * sv[:, 0]]


def is_stabilizable(A, B, *, continuous: bool = False, tol: float = 1e-8) -> bool:
    """PBH test: every mode of A with |lambda| >= 1 (discrete) or Re lambda >= 0 (continuous)
    is controllable from B. A (n, n), B (n, m); ``tol`` bounds the smallest singular value of
    ``[A - lambda I, B]`` relative to its largest, B's columns normalised: rescaling B's columns
    (the inputs' units) never changes the answer."""
    A, B, _, _ = _system(A, B)
    return _pbh_bad_modes(A, B, continuous, tol).size == 0


def is_detectable(Q, A, *, continuous: bool = False, tol: float = 1e-8) -> bool:
    """PBH test: every unstable mode of A is seen by the state cost Q (n, n) PSD.

    Uses ``rank [A - lambda I; Q] = n`` (Q and its square root C, Q = C^T C, share a null
    space), i.e. stabilisability of the dual pair (A^T, Q); relative like
    :func:`is_stabilizable`, so ``c Q`` is detectable exactly when Q is, for any ``c > 0``.
    """
    A = _square("A", A)
    Q = check_psd("Q", as_array("Q", Q, shape=A.shape))
    return _pbh_bad_modes(A.T, Q, continuous, tol).size == 0


def _check_pbh(A, B, Q, continuous: bool) -> None:
    """Raise ``ValueError`` unless (A, B) is stabilisable and (Q, A) detectable."""
    region = "Re(lambda) >= 0" if continuous else "|lambda| >= 1"
    bad = _pbh_bad_modes(A, B, continuous, PBH_RTOL)
    if bad.size:
        raise ValueError(f"(A, B) is not stabilisable: eigenvalue(s) {np.round(bad, 6)} of A "
                         f"with {region} are uncontrollable (PBH test)")
    bad = _pbh_bad_modes(A.T, Q, continuous, PBH_RTOL)
    if bad.size:
        raise ValueError(f"(Q, A) is not detectable: eigenvalue(s) {np.round(bad, 6)} of A "
                         f"with {region} are not penalised by Q (PBH test)")


def _equilibrate_inputs(B: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """Rescale the inputs, ``u = D v`` with ``D = diag(R)^(-1/2)``: returns ``B D``, ``D R D``
    (unit diagonal) and ``d = diag(D)``; the gain of the original problem is ``d[:, None] * K_v``.

    An exact change of units that leaves the problem unchanged, but makes a diagonal R with
    entries decades apart (diag(1e-8, 1e8), which scipy's CARE calls "numerically singular")
    the identity."""
    d = 1.0 / np.sqrt(np.diag(R))
    return B * d, R * np.outer(d, d), d


def _check_solution(A: np.ndarray, B: np.ndarray, K: np.ndarray, P: np.ndarray,
                    continuous: bool, solver: str) -> None:
    """Raise :class:`LQRConvergenceError` unless ``K``, ``P`` are finite and ``A + B K`` is
    stable: the stabilising Riccati solution, never NaN/inf or a non-stabilising one."""
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        raise LQRConvergenceError(f"{solver} returned a non-finite solution (NaN or inf in P or "
                                  "K): the problem is too ill-conditioned to solve in float64")
    lam = np.linalg.eigvals(A + B @ K)
    worst = float(np.max(lam.real)) if continuous else float(np.max(np.abs(lam)))
    if (worst >= 0.0) if continuous else (worst >= 1.0):
        what = "max Re(lambda)" if continuous else "spectral radius"
        raise LQRConvergenceError(
            f"{solver} returned a solution that is not stabilising ({what} of A + B K = "
            f"{worst:.6g}): (A, B) is not stabilisable or (Q, A) not detectable to working "
            "precision")


def _check_infinite(A, B, Q, R, continuous: bool):
    A, B, n, m = _system(A, B)
    Q, R = _weights(Q, R, n, m)
    _check_pbh(A, B, Q, continuous)
    return A, B, Q, R
