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

Modules: :mod:`~gpslab.algos.lqr.results` (result records, the warning and the error),
:mod:`~gpslab.algos.lqr.riccati` (argument checks, the one discrete Riccati backup, the
``[x; 1]`` augmentation, PBH tests), :mod:`~gpslab.algos.lqr.discrete` (2.1.1, 2.1.2,
2.2.1-2.2.3), :mod:`~gpslab.algos.lqr.continuous` (2.1.3, 2.1.4) and
:mod:`~gpslab.algos.lqr.nonlinear` (2.2.4-2.2.6). Import from the package; every public name
is re-exported here.

Conventions (those of the thesis, Algorithm 1):

* cost ``J = sum_t (x_t^T Q x_t + u_t^T R u_t) + x_N^T Q_N x_N`` -- no factor 1/2 -- and
  cost-to-go ``V_t(x) = x^T P[t] x``;
* gains carry the minus sign: the policy is ``u = K x`` with
  ``K = -(R + B^T P B)^-1 B^T P A`` (python-control's ``dlqr``/``lqr`` and most textbooks
  return the opposite sign for ``u = -K x``: their K is ``-K`` here);
* everything is returned in **forward time order**: ``K[t]`` is applied at time step ``t`` and
  ``P[t]`` is the cost-to-go matrix at time ``t`` (``P[N] = Q_N``). The thesis indexes by
  steps-to-go instead: its ``K_i``, ``P_i`` are ``K[N - i]``, ``P[N - i]`` here.

Conventions of the iLQR / DDP backward pass, and how to convert. The backward pass of iLQR
(thesis chapter 3, gpslab's shared LQ pieces) uses the DDP convention instead: a quadratic
model **with** 1/2 factors, ``l ~ 1/2 dz^T H dz + g^T dz`` with ``dz = [dx; du]`` and
``V ~ 1/2 dx^T V_xx dx + V_x^T dx``, and a policy acting on **deviations** from a reference,
``u = u_ref + k + K (x - x_ref)`` with ``K = -Q_uu^-1 Q_ux``, ``k = -Q_uu^-1 Q_u``. So:

* weights: the thesis stage cost ``x^T Q x + u^T R u + 2 u^T S x`` is the DDP model with
  ``H = 2 [[Q, S^T], [S, R]]``, and ``V_xx = 2 P``;
* gains: ``K_ilqr = K_lqr``, the same matrix with the same sign (both include the minus): the
  factor 2 scales ``Q_uu`` and ``Q_ux`` alike and cancels in ``-Q_uu^-1 Q_ux``, so the cost
  scale never changes a gain;
* feed-forward: about a reference (x_ref, u_ref) of a linear system, ``u = K x`` reads
  ``u = u_ref + k + K (x - x_ref)`` with ``k = K x_ref - u_ref``. :func:`affine_lqr`
  (``u = K x + k``) and :func:`track_trajectory_lqr` (``u = u*_t + k_t + K_t (x - x*_t)``) are
  already in that form, with the same signs.

:func:`iterative_lq` is the one solver here that works in the DDP convention inside: it builds
each LQ problem with :func:`gpslab.lq.quadratize` and solves it with the shared backward pass
(:func:`gpslab.backward.backward_pass`), the proximity term and the convexification floor
``min_eig`` converted from the thesis's scale by these rules; its gains ``K`` read as
``track_trajectory_lqr``'s.

``tests/test_lqr.py::test_ddp_convention_conversion`` checks these rules against a DDP
backward pass written out in the test.

Argument checks are relative to the problem's own scale (so multiplying Q and R by a common
factor, or changing the units of an input, never changes a verdict or a gain): a weight is
symmetric when ``max |M - M^T| <= 1e-9 max |M|`` and is then symmetrised (the same rule for
every solver, :data:`gpslab.validation.SYM_RTOL`; beyond it ``ValueError`` names the argument
and the asymmetry); PSD when its smallest eigenvalue is ``>= -1e-9`` times its largest
magnitude; PD when its Cholesky factor exists; the PBH tests normalise B's (and, for
detectability, Q's) columns and compare singular values relative to the largest. No solver
returns NaN/inf: an overflowing recursion, a failed scipy solve or a non-stabilising result
raises :class:`LQRConvergenceError`.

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

from gpslab.algos.lqr.continuous import continuous_finite_lqr, continuous_infinite_lqr
from gpslab.algos.lqr.discrete import (
    affine_lqr,
    finite_horizon_lqr,
    infinite_horizon_lqr,
    stochastic_lqr,
    time_varying_lqr,
    value_iteration_lqr,
)
from gpslab.algos.lqr.nonlinear import (
    StateTrackingPolicy,
    TrajectoryTrackingPolicy,
    iterative_lq,
    track_state_lqr,
    track_trajectory_lqr,
)
from gpslab.algos.lqr.results import (
    AffineLQRResult,
    ContinuousLQRResult,
    FiniteLQRResult,
    IterativeLQResult,
    LinearizationWarning,
    LQRConvergenceError,
    SteadyStateLQR,
    StochasticLQRResult,
)
from gpslab.algos.lqr.riccati import is_detectable, is_stabilizable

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
