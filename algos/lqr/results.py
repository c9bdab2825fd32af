"""Result records, the warning and the error of :mod:`gpslab.algos.lqr`.

Every record is a ``NamedTuple`` of numpy arrays in forward time order (``K[t]`` is applied at
step ``t``); shapes are given per field. See the package docstring for the sign and scale
conventions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "AffineLQRResult",
    "ContinuousLQRResult",
    "FiniteLQRResult",
    "IterativeLQResult",
    "LQRConvergenceError",
    "LinearizationWarning",
    "SteadyStateLQR",
    "StochasticLQRResult",
]


# ---------------------------------------------------------------------------------------------
# Results, warnings, errors
# ---------------------------------------------------------------------------------------------
class LinearizationWarning(UserWarning):
    """A linearisation is used away from where it is valid (e.g. an infeasible trajectory)."""


class LQRConvergenceError(RuntimeError):
    """A Riccati solve failed: value iteration did not converge within its budget, a
    recursion overflowed float64, or a solver found no finite stabilising solution."""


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
