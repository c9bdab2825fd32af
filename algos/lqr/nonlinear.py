"""LQR on nonlinear discrete systems (thesis 2.2.4-2.2.6): hold a fixed point, track a
trajectory (TVLQR) and the general iterative LQ scheme.

The dynamics are a batched step ``f(x (B, n), u (B, m)) -> (B, n)`` or any object with
``step_state`` (a :class:`gpslab.simulator.Simulator`); they are linearised by central finite
differences (:func:`gpslab.simulator.fd_jacobians`), one batched call per linearisation.
The trackers solve the thesis's LQR problems (no 1/2 factors) with the package's Riccati
backup; :func:`iterative_lq` builds its LQ problems with :func:`gpslab.lq.quadratize` and solves
them with the backward pass every optimiser shares (:func:`gpslab.backward.backward_pass`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gpslab.algos.lqr.discrete import infinite_horizon_lqr
from gpslab.algos.lqr.results import IterativeLQResult, LinearizationWarning, LQRConvergenceError
from gpslab.algos.lqr.riccati import _augment, _riccati, _sequence
from gpslab.backward import backward_pass
from gpslab.costs import Cost
from gpslab.lq import LinearGaussianController, LQApproximation, quadratize
from gpslab.sampling import open_loop, sample
from gpslab.simulator import fd_jacobians
from gpslab.validation import as_array, check_horizon, check_pd, check_positive, check_psd

__all__ = [
    "StateTrackingPolicy",
    "TrajectoryTrackingPolicy",
    "iterative_lq",
    "track_state_lqr",
    "track_trajectory_lqr",
]

StateDifference = Callable[[np.ndarray, np.ndarray], np.ndarray]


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


class _StepSystem:
    """A batched step function seen as a simulator without control limits (for the sampler
    and :func:`gpslab.lq.quadratize`), with ``cost`` when one is given."""

    def __init__(self, step: Callable, diff: StateDifference | None, n: int, m: int,
                 cost: Cost | None = None):
        self._fn, self._diff = step, diff
        self.state_dim, self.action_dim = n, m
        self.action_low, self.action_high = np.full(m, -np.inf), np.full(m, np.inf)
        self.cost = cost

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = np.asarray(self._fn(x, u), dtype=float)
        if out.shape != x.shape:
            raise ValueError(f"dynamics returned shape {out.shape} for states of shape {x.shape}")
        return out

    def state_difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _difference(self._diff, a, b)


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


def _proximal(lq: LQApproximation, alpha: float, min_eig: float) -> LQApproximation:
    """The LQ model of the thesis's cost ``(1 - alpha) J + alpha (||dx||^2 + ||du||^2)``,
    convexified (2.2.6), in the 1/2-factor form of :class:`gpslab.lq.LQApproximation`.

    The thesis's quadratic model of a step, ``z^T M z`` with ``z = [dx; du]`` and no 1/2, is
    ``M = (1 - alpha)/2 H + alpha I`` for the cost's Hessian H, raised to eigenvalues
    >= ``min_eig`` (:func:`_convexify`); in the 1/2-factor form its Hessian is ``2 M`` and its
    gradient ``(1 - alpha) g``. The terminal model alike, on dx alone.
    """
    T, n, m = lq.horizon, lq.state_dim, lq.action_dim
    H = np.zeros((T, n + m, n + m))
    H[:, :n, :n], H[:, n:, n:] = lq.lxx, lq.luu
    H[:, n:, :n] = lq.lux
    H[:, :n, n:] = np.swapaxes(lq.lux, 1, 2)
    M = _convexify(0.5 * (1 - alpha) * H + alpha * np.eye(n + m), min_eig)
    M_N = _convexify((0.5 * (1 - alpha) * lq.vxx + alpha * np.eye(n))[None], min_eig)[0]
    return lq.replace(lx=(1 - alpha) * lq.lx, lu=(1 - alpha) * lq.lu, lxx=2 * M[:, :n, :n],
                      luu=2 * M[:, n:, n:], lux=2 * M[:, n:, :n], vx=(1 - alpha) * lq.vx,
                      vxx=2 * M_N)


#: the backward pass's regulariser for :func:`iterative_lq`: the convexified models make
#: Q_uu >= 2 min_eig I, so none is needed, and this is the least the pass accepts
_NO_REGULARISATION = float(np.finfo(float).tiny)


def iterative_lq(dynamics, x0, u_init, cost: Cost, *, alpha: float = 0.5, max_iter: int = 100,
                 tol: float = 1e-8, state_difference=None, fd_eps: float = 1e-5,
                 min_eig: float = 1e-6) -> IterativeLQResult:
    """The general iterative LQ scheme of thesis 2.2.6.

    Repeats: (1) execute the current policy from ``x0`` (:func:`gpslab.sampling.sample`);
    (2) take the LQ approximation around the executed trajectory
    (:func:`gpslab.lq.quadratize`: the dynamics by central finite differences, the cost's
    ``running_derivatives`` / ``terminal_derivatives``), with the proximity term below;
    (3) solve the resulting LTV LQ problem in the deviations ``dx = x (-) x^(i)``,
    ``du = u - u^(i)`` (:func:`gpslab.backward.backward_pass`, unconstrained), giving
    ``u_t = u_t^(i) + k_t + K_t (x_t - x_t^(i))``; until the cost stops changing.

    The proximity term: the thesis replaces the cost by
    ``(1 - alpha) J + alpha (||x_t - x_t^(i)||^2 + ||u_t - u_t^(i)||^2)``, summed over all t
    (terminal state included), so each LQ step stays near the points where its approximation
    was taken; alpha = 0 is the plain scheme, alpha -> 1 takes ever smaller steps. The
    proximity term vanishes with its gradient at a fixed point, so fixed points are those of
    the original problem. Where the expanded cost is still not convex, the penalty on each
    step's deviations is raised further (the thesis's last remark) until its quadratic model
    ``[[Q_t, S_t^T], [S_t, R_t]]`` (thesis scale, no 1/2) has eigenvalues >= ``min_eig``.
    Note that the proximity term is in squared state/control units while J is in cost units:
    choose alpha with the cost's scale in mind (a cost with small curvature needs a small
    alpha to move at all). There is no line search or regularisation schedule (see the iLQR
    module for those), and the last iterate is returned even if the cost went up.

    Parameters
    ----------
    dynamics : callable or Simulator  batched step ``f(x (B, n), u (B, m)) -> (B, n)``.
    x0 : (n,)  initial state.   u_init : (N, m)  initial (open-loop) controls, the policy pi^(0).
    cost : gpslab.costs.Cost  running ``l(x, u, t)`` and terminal ``l_N(x)`` costs.
    alpha : float in [0, 1)  proximity weight.
    max_iter : int  LQ iterations at most.   tol : float  stop when the relative cost change
        ``|J_i - J_(i-1)| <= tol * max(1, |J_(i-1)|)``.
    state_difference, fd_eps : see :func:`track_state_lqr`.
    min_eig : float  eigenvalue floor of each step's convexified quadratic model.

    Returns
    -------
    IterativeLQResult (trajectory, gains, per-iteration costs, converged flag). Raises
    :class:`LQRConvergenceError` when a backward pass overflows.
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
    min_eig = check_positive("min_eig", min_eig, allow_zero=True)
    system = _StepSystem(step, diff, n, m, cost)

    def execute(x_ref, u_ref, K, k):
        """Step (1): roll the policy out (the one sampler, :func:`gpslab.sampling.sample`)."""
        if K is None:
            run = open_loop(system, x0, u_ref)
        else:
            run = sample(system, LinearGaussianController(K, k, x_ref, u_ref), x0, cost=False,
                         native=False)
        if not run.finite[0, 0]:
            raise ValueError("dynamics returned non-finite states")
        return run.x[0, 0], run.u[0, 0]

    x, u = execute(None, u, None, None)
    costs = [float(cost.total(x, u))]
    K = np.zeros((N, m, n))
    converged = False
    for i in range(max_iter):
        # Step (2): the LQ approximation around the executed trajectory, proximity included
        lq = _proximal(quadratize(system, x, u, derivatives="fd", fd_eps=fd_eps), alpha,
                       min_eig)
        # Step (3): the LTV LQ backup on the deviations (no control limits)
        res = backward_pass(lq, _NO_REGULARISATION, system.action_low, system.action_high,
                            mode="clamp")
        if res.fail_t >= 0:
            raise LQRConvergenceError(
                f"the LQ backup of iteration {i} overflowed at t={res.fail_t} of N={N} "
                "(cost-to-go beyond float64): shorten the horizon or raise alpha")
        K = res.K
        x, u = execute(x, u, K, res.k)
        costs.append(float(cost.total(x, u)))
        if abs(costs[-1] - costs[-2]) <= tol * max(1.0, abs(costs[-2])):
            converged = True
            break
    return IterativeLQResult(x, u, K.copy(), np.asarray(costs), converged)
