"""Linear-Gaussian fits from samples for MDGPS: the time-varying dynamics and the linearisation of
the global policy, each with an optional Gaussian-mixture NIW prior (Levine & Abbeel 2014;
thesis 4.2). The simulator's derivatives are never used: everything comes from the samples.

=====================================  ==========================================================
function                               what (reference)
=====================================  ==========================================================
:func:`unwrap`                         states in a continuous chart (no jump where an angle
                                       crosses +-pi), via the simulator's ``state_difference``
:func:`transition_tuples`              rows ``[x_t, u_t, x_{t+1}]`` for the dynamics prior
:func:`policy_tuples`                  rows ``[x_t, u_pol_t]`` for the policy prior
:func:`fit_linear_gaussian`            one regression ``y ~ N(F z + f, cov)``: MAP joint Gaussian
                                       under an NIW prior, then conditioning (L&A 2014, app. A)
:func:`fit_dynamics`                   ``x_{t+1} ~ N(fx_t x_t + fu_t u_t + fc_t, dyn_cov_t)``,
                                       every t at once (L&A 2014 sec. 3.1-3.2; thesis 4.2)
:func:`fit_policy_linearization`       ``pi(u | x_t) ~ N(K_t x + k_t, Sigma_t)`` around the samples
                                       (Montgomery & Levine 2016 sec. 4; cbfinn/gps's policy prior)
:class:`~gpslab.algos.mdgps.prior.GMMPrior`  the mixture prior itself
=====================================  ==========================================================

The fit, for rows ``p_i = [z_i; y_i]`` (N of them, D = dz + dy) with empirical mean ``mu_hat``
and (biased) covariance ``S_hat``::

    no prior:   Sigma = S_hat
    NIW prior:  Sigma = (N S_hat + Phi + N m / (N + m) (mu_hat - mu0)(mu_hat - mu0)^T) / (N + n0)
    Sigma += reg I_D
    F = Sigma_yz Sigma_zz^-1,  f = mu_hat_y - F mu_hat_z,  cov = Sigma_yy - F Sigma_zz F^T

The mean stays the empirical one (as Levine & Abbeel): the samples are local to the current
trajectory, and the prior's mean (an average over many iterations' states) would pull the fit
away from where it is used. ``reg`` on the z block is ridge regularisation of F; on the y block
it keeps ``cov`` positive definite (the Schur complement of a matrix >= reg I is >= reg I).
Without a prior and with ``reg = 0`` this is exactly least squares with an intercept, and
``cov`` the maximum-likelihood residual covariance (residuals' scatter / N).

All of it is batched over time steps (one ``(T, N, D)`` array, one mixture evaluation for all
steps); no Python loop runs over samples or steps.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import numpy as np

from gpslab.algos.mdgps.prior import GMMPrior, _limit_threads
from gpslab.simulator import CountedSimulator
from gpslab.validation import as_array, check_positive

__all__ = [
    "GMMPrior",
    "LinearGaussianDynamics",
    "affine",
    "fit_dynamics",
    "fit_linear_gaussian",
    "fit_policy_linearization",
    "observe",
    "policy_tuples",
    "transition_tuples",
    "unwrap",
]


def _swap(a: np.ndarray) -> np.ndarray:
    return np.swapaxes(a, -1, -2)


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + _swap(a))


# -- the record ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class LinearGaussianDynamics:
    """x_{t+1} = fx_t x_t + fu_t u_t + fc_t + w_t, w_t ~ N(0, dyn_cov_t), in the chart the data
    were given in (for wrapping states, the continuous chart of :func:`unwrap`). The names are
    those of :class:`gpslab.lq.LQApproximation`, whose defect ``fc`` about the origin is this
    constant term.

    Attributes
    ----------
    fx : (T, n, n)       d x_{t+1} / d x_t
    fu : (T, n, m)       d x_{t+1} / d u_t
    fc : (T, n)          constant term (state units)
    dyn_cov : (T, n, n)  transition-noise covariance (state units^2), symmetric positive definite

    Properties ``horizon`` T, ``state_dim`` n, ``action_dim`` m. Arrays are float64,
    C-contiguous; treat them as read-only.
    """

    fx: np.ndarray
    fu: np.ndarray
    fc: np.ndarray
    dyn_cov: np.ndarray

    def __post_init__(self) -> None:
        fx = as_array("fx", self.fx, ndim=3)
        T, n, n2 = fx.shape
        if n2 != n:
            raise ValueError(f"fx must have shape (T, n, n), got {fx.shape}")
        fu = as_array("fu", self.fu, ndim=3)
        if fu.shape[:2] != (T, n) or fu.shape[2] < 1:
            raise ValueError(f"fu must have shape ({T}, {n}, m) with m >= 1, got {fu.shape}")
        fc = as_array("fc", self.fc, shape=(T, n))
        cov = _sym(as_array("dyn_cov", self.dyn_cov, shape=(T, n, n)))
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            bad = np.flatnonzero(np.linalg.eigvalsh(cov)[:, 0] <= 0)
            raise ValueError(f"dyn_cov must be positive definite at every step; it is not at "
                             f"t = {bad[:5].tolist()}") from None
        for name, v in (("fx", fx), ("fu", fu), ("fc", fc), ("dyn_cov", cov)):
            object.__setattr__(self, name, np.ascontiguousarray(v))

    @property
    def horizon(self) -> int:
        return self.fx.shape[0]

    @property
    def state_dim(self) -> int:
        return self.fx.shape[1]

    @property
    def action_dim(self) -> int:
        return self.fu.shape[2]

    def predict(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Mean next states ``fx_t x_t + fu_t u_t + fc_t`` for X (..., T, n), U (..., T, m) ->
        (..., T, n) (same chart as the fit)."""
        T, n, m = self.horizon, self.state_dim, self.action_dim
        X = as_array("X", X)
        U = as_array("U", U)
        if X.shape[-2:] != (T, n) or U.shape[-2:] != (T, m) or X.shape[:-2] != U.shape[:-2]:
            raise ValueError(f"X and U must have shapes (..., {T}, {n}) and (..., {T}, {m}) with "
                             f"the same leading dimensions, got {X.shape} and {U.shape}")
        return affine(self.fx, self.fu, self.fc, X, U, "tij,...tj->...ti")


def affine(fx: np.ndarray, fu: np.ndarray, fc: np.ndarray, X: np.ndarray, U: np.ndarray,
           subscripts: str = "tij,tj->ti") -> np.ndarray:
    """``fx_t x_t + fu_t u_t + fc_t``, as one product of ``[fx | fu]`` with ``[x; u]`` (the
    regression's own form, so every caller rounds alike); ``subscripts`` the einsum of that
    product for the leading shapes of X (..., T, n) and U (..., T, m)."""
    F = np.concatenate([fx, fu], axis=2)
    return np.einsum(subscripts, F, np.concatenate([X, U], axis=-1)) + fc


# -- charts and tuples --------------------------------------------------------------------------
def unwrap(x: np.ndarray, state_difference: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
           anchor: np.ndarray | None = None) -> np.ndarray:
    """Trajectories in a continuous chart, so that a sample crossing +-pi is not a jump.

    Parameters
    ----------
    x : (S, T+1, n) or (T+1, n)
        States as the simulator reports them (angles wrapped). Finite.
    state_difference : callable ``(x1 (..., n), x0 (..., n)) -> x1 (-) x0 (..., n)`` or None
        The simulator's tangent-space difference (angles wrapped to [-pi, pi)); None: plain
        subtraction, and ``x`` is returned unchanged (a copy).
    anchor : (n,) or None
        A state the chart is centred on; default ``x[0, 0]`` (``x[0]`` for 2-D input).

    Returns
    -------
    (same shape as x) ``x~_0 = anchor + d(x_0, anchor)``, ``x~_{t+1} = x~_t + d(x_{t+1}, x_t)``
    with ``d = state_difference``: each trajectory is continuous (a step of a wrapped angle
    changes it by the wrapped difference), and every trajectory starts within half a turn of
    ``anchor``. Wrapping the result gives back ``x``. The chart follows each trajectory: two
    samples that ran round in opposite directions end up a full turn apart, as they should for
    a regression that is local in time.
    """
    x = as_array("x", x)
    if x.ndim not in (2, 3) or x.shape[-2] < 1:
        raise ValueError(f"x must have shape (S, T+1, n) or (T+1, n), got {x.shape}")
    if state_difference is None:
        return x.copy()
    if not callable(state_difference):
        raise TypeError(f"state_difference must be callable or None, got "
                        f"{type(state_difference).__name__}")
    single = x.ndim == 2
    xs = x[None] if single else x
    n = xs.shape[-1]
    a = xs[0, 0] if anchor is None else as_array("anchor", anchor, shape=(n,))
    steps = np.asarray(state_difference(xs[:, 1:], xs[:, :-1]), dtype=float)
    start = np.asarray(state_difference(xs[:, 0], np.broadcast_to(a, xs[:, 0].shape).copy()),
                       dtype=float)
    if steps.shape != xs[:, 1:].shape or start.shape != xs[:, 0].shape:
        raise ValueError(f"state_difference must return the shape of its arguments, got "
                         f"{steps.shape} for {xs[:, 1:].shape}")
    out = np.empty_like(xs)
    out[:, 0] = a + start
    out[:, 1:] = out[:, :1] + np.cumsum(steps, axis=1)
    return out[0] if single else out


def _check_samples(X: np.ndarray, U: np.ndarray, *, x_name: str, u_name: str, extra_state: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """X (S, T+extra, n), U (S, T, m): shapes and finiteness, errors naming the samples."""
    X = as_array(x_name, X, ndim=3, finite=False)
    U = as_array(u_name, U, ndim=3, finite=False)
    S, T = U.shape[:2]
    if X.shape[0] != S or X.shape[1] != T + extra_state or T < 1:
        want = "T+1" if extra_state else "T"
        raise ValueError(f"{x_name} must have shape (S, {want}, n) for {u_name} of shape (S, T, m) "
                         f"= {U.shape} with T >= 1, got {X.shape}")
    for name, a in ((x_name, X), (u_name, U)):
        bad = ~np.isfinite(a).all(axis=(1, 2))
        if bad.any():
            raise ValueError(f"{name} has non-finite entries (NaN or inf) in samples "
                             f"{np.flatnonzero(bad)[:10].tolist()} (rollouts that diverged?); drop "
                             f"them (Samples.finite) before fitting")
    return X, U


def transition_tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Rows ``[x_t, u_t, x_{t+1}]`` (S*T, 2n+m), trajectory-major (sample i's T rows together),
    from X (S, T+1, n) and U (S, T, m): the points of a dynamics :class:`GMMPrior`
    (``prior.update(transition_tuples(X, U), S)``)."""
    X, U = _check_samples(X, U, x_name="X", u_name="U", extra_state=1)
    S, T = U.shape[:2]
    return np.concatenate([X[:, :-1], U, X[:, 1:]], axis=2).reshape(S * T, -1)


def policy_tuples(X: np.ndarray, U_pol: np.ndarray) -> np.ndarray:
    """Rows ``[x_t, u_pol_t]`` (S*T, n+m), trajectory-major, from X (S, T, n) and the policy's
    mean actions U_pol (S, T, m): the points of a policy :class:`GMMPrior`."""
    X, U_pol = _check_samples(X, U_pol, x_name="X", u_name="U_pol", extra_state=0)
    S, T = U_pol.shape[:2]
    return np.concatenate([X, U_pol], axis=2).reshape(S * T, -1)


# -- the kernel ---------------------------------------------------------------------------------
def _fit_joint(Z: np.ndarray, Y: np.ndarray, weights: np.ndarray | None, prior, reg: float,
               where: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B regressions at once: Z (B, N, dz), Y (B, N, dy), weights (B, N) summing to 1 or None,
    prior ``(mu0 (B, D), Phi (B, D, D), m, n0)`` or None -> F (B, dy, dz), f (B, dy),
    cov (B, dy, dy). ``where`` names the batch index in errors (e.g. "t")."""
    B, N, dz = Z.shape
    P = np.concatenate([Z, Y], axis=2)
    D = P.shape[2]
    if weights is None:
        mean = P.mean(axis=1)
        diff = P - mean[:, None]
        scatter = _swap(diff) @ diff                     # N * S_hat
    else:
        mean = np.einsum("bn,bni->bi", weights, P)
        diff = P - mean[:, None]
        scatter = N * (_swap(diff * weights[..., None]) @ diff)
    if prior is None:
        sigma = scatter / N
    else:
        mu0, phi, m, n0 = prior
        dm = mean - mu0
        sigma = (scatter + phi + (N * m / (N + m)) * (dm[:, :, None] * dm[:, None, :])) / (N + n0)
    sigma = _sym(sigma)
    diag = np.arange(D)
    sigma[:, diag, diag] += reg
    szz, szy, syy = sigma[:, :dz, :dz], sigma[:, :dz, dz:], sigma[:, dz:, dz:]
    at = (lambda b: f" at {where} = {b[:5].tolist()}") if where else (lambda b: "")
    try:
        np.linalg.cholesky(szz)
    except np.linalg.LinAlgError:
        bad = np.flatnonzero(np.linalg.eigvalsh(szz)[:, 0] <= 0)
        raise ValueError(f"the regressors' covariance is singular{at(bad)} ({N} rows for "
                         f"{dz} regressors); use reg > 0 or a prior") from None
    Ft = np.linalg.solve(szz, szy)                        # (B, dz, dy) = F^T
    F = _swap(Ft)
    f = mean[:, dz:] - np.einsum("bij,bj->bi", F, mean[:, :dz])
    cov = _sym(syy - _swap(szy) @ Ft)
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(cov)
        bad = np.flatnonzero(lam[:, 0] <= 0)
        if reg <= 0:
            raise ValueError(f"the residual covariance is singular{at(bad)}: the data are fitted "
                             f"exactly in some direction; use reg > 0 or a prior") from None
        # only rounding can get below reg here (see the module docstring): clip to it
        lam = np.maximum(lam, reg)
        cov = _sym((vec * lam[:, None, :]) @ _swap(vec))
    return F, f, cov


def _one_thread(fn):
    """Run ``fn`` with the BLAS/OpenMP pools at one thread: numpy's batched solves and
    factorisations call LAPACK once per (small) matrix, where more threads only add overhead
    (up to 2x slower measured with two threads on the busy 2-core reference machine)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _limit_threads(1):
            return fn(*args, **kwargs)

    return wrapper


def _check_reg(reg) -> float:
    return check_positive("reg", reg, allow_zero=True)


def _check_count(N: int, dz: int, reg: float, what: str) -> None:
    if N < 2:
        raise ValueError(f"{what}: {N} row(s) per regression; without a prior at least 2 are "
                         f"needed")
    if reg == 0 and N < dz + 1:
        raise ValueError(f"{what}: {N} rows per regression for {dz} regressors and an intercept; "
                         f"without a prior and with reg = 0 at least {dz + 1} are needed")


def _prior_tuple(prior, mu_shape: tuple[int, ...]):
    """Validate a user-given NIW tuple (mu0, Phi, m, n0) against mu0's expected shape."""
    try:
        mu0, phi, m, n0 = prior
    except (TypeError, ValueError):
        raise TypeError("prior must be None, a GMMPrior or a tuple (mu0, Phi, m, n0)") from None
    mu0 = as_array("prior mu0", mu0, shape=mu_shape)
    D = mu_shape[-1]
    phi = as_array("prior Phi", phi, shape=(*mu_shape, D))
    return mu0, _sym(phi), check_positive("prior m", m, allow_zero=True), check_positive(
        "prior n0", n0)


# -- public fits --------------------------------------------------------------------------------
@_one_thread
def fit_linear_gaussian(Z: np.ndarray, Y: np.ndarray, prior=None, *, reg: float = 1e-6,
                        weights: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One linear-Gaussian regression ``y ~ N(F z + f, cov)`` (see the module docstring).

    Parameters
    ----------
    Z : (N, dz), Y : (N, dy)
        Rows of regressors and targets (any units; finite).
    prior : None, a :class:`GMMPrior` over rows ``[z, y]`` (evaluated at these rows), or a
        NIW tuple ``(mu0 (dz+dy,), Phi (dz+dy, dz+dy), m >= 0, n0 > 0)`` over the joint
        ``[z, y]`` (see :meth:`GMMPrior.eval`). None: maximum likelihood, which needs N >= 2
        rows (and N >= dz + 1 with ``reg = 0``).
    reg : float >= 0
        Added to the joint covariance's diagonal (units of z^2 and y^2): ridge on F, floor of
        cov's eigenvalues.
    weights : (N,) or None
        Non-negative row weights (normalised here); None: equal.

    Returns
    -------
    F (dy, dz), f (dy,), cov (dy, dy) symmetric positive definite.
    """
    Z = as_array("Z", Z, ndim=2)
    Y = as_array("Y", Y, ndim=2)
    if Y.shape[0] != Z.shape[0]:
        raise ValueError(f"Z and Y must have the same number of rows, got shapes {Z.shape} and "
                         f"{Y.shape}")
    N, dz = Z.shape
    dy = Y.shape[1]
    if dz < 1 or dy < 1:
        raise ValueError(f"Z and Y need at least one column, got shapes {Z.shape} and {Y.shape}")
    reg = _check_reg(reg)
    w = None
    if weights is not None:
        w = as_array("weights", weights, shape=(N,))
        if (w < 0).any() or w.sum() <= 0:
            raise ValueError("weights must be non-negative with a positive sum")
        w = (w / w.sum())[None]
    if prior is None:
        n_eff = N if w is None else int(np.count_nonzero(w))
        _check_count(n_eff, dz, reg, "fit_linear_gaussian")
        niw = None
    elif isinstance(prior, GMMPrior):
        if prior.dim != dz + dy:
            raise ValueError(f"prior must be over rows [z, y] of {dz + dy} dimensions, its points "
                             f"have {prior.dim}")
        mu0, phi, m, n0 = prior.eval(np.concatenate([Z, Y], axis=1)[None])
        niw = (mu0, phi, m, n0)
    else:
        mu0, phi, m, n0 = _prior_tuple(prior, (dz + dy,))
        niw = (mu0[None], phi[None], m, n0)
    F, f, cov = _fit_joint(Z[None], Y[None], w, niw, reg)
    return F[0], f[0], cov[0]


def _prior_for(prior, pts: np.ndarray, name: str):
    """Evaluate a GMMPrior on (T, S, D) tuples, checking its dimension."""
    if not isinstance(prior, GMMPrior):
        raise TypeError(f"prior must be a GMMPrior or None, got {type(prior).__name__}")
    if prior.dim != pts.shape[2]:
        raise ValueError(f"prior must be over {name} of {pts.shape[2]} dimensions, its points "
                         f"have {prior.dim}")
    return prior.eval(pts)


@_one_thread
def fit_dynamics(X: np.ndarray, U: np.ndarray, *, prior: GMMPrior | None = None,
                 reg: float = 1e-6) -> LinearGaussianDynamics:
    """Per time step t, regress X[:, t+1] on [X[:, t], U[:, t]] over the S samples.

    Parameters
    ----------
    X : (S, T+1, n)
        Sampled states, already in a continuous chart (:func:`unwrap` for wrapping states).
    U : (S, T, m)
        The controls applied.
    prior : GMMPrior over rows ``[x_t, u_t, x_{t+1}]`` (2n+m dimensions; updated with
        :func:`transition_tuples`), or None
        Evaluated at each step's S tuples. None: maximum likelihood per step (S >= 2; a
        well-determined fit needs S >= n + m + 1, fewer is ridge-regularised by ``reg``).
    reg : float >= 0
        See :func:`fit_linear_gaussian` (state and control units squared).

    Returns
    -------
    :class:`LinearGaussianDynamics` with T steps. All steps are fitted in one batched solve.
    """
    X, U = _check_samples(X, U, x_name="X", u_name="U", extra_state=1)
    reg = _check_reg(reg)
    S, T, m = U.shape
    n = X.shape[2]
    Z = np.swapaxes(np.concatenate([X[:, :-1], U], axis=2), 0, 1)     # (T, S, n+m)
    Y = np.swapaxes(X[:, 1:], 0, 1)                                    # (T, S, n)
    if prior is None:
        _check_count(S, n + m, reg, "fit_dynamics (S samples)")
        niw = None
    else:
        niw = _prior_for(prior, np.concatenate([Z, Y], axis=2), "[x_t, u_t, x_{t+1}] tuples")
    F, f, cov = _fit_joint(Z, Y, None, niw, reg, where="t")
    return LinearGaussianDynamics(F[:, :, :n], F[:, :, n:], f, cov)


@_one_thread
def fit_policy_linearization(X: np.ndarray, U_pol: np.ndarray, pol_var: np.ndarray, *,
                             prior: GMMPrior | None = None, reg: float = 1e-6
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linearise a global policy around samples.

    Parameters
    ----------
    X : (S, T, n)
        Sampled states at t = 0..T-1 (the chart the controllers use).
    U_pol : (S, T, m)
        The policy's mean actions at those states (control units).
    pol_var : (m,)
        The policy's own action variance (control units^2), >= 0.
    prior : GMMPrior over rows ``[x_t, u_pol_t]`` (n+m dimensions; :func:`policy_tuples`), or
        None.
    reg : float >= 0
        See :func:`fit_linear_gaussian`.

    Returns
    -------
    K (T, m, n), k (T, m), Sigma (T, m, m): ``pi(u | x_t) ~ N(K_t x + k_t, Sigma_t)`` in
    absolute coordinates, ``Sigma_t`` = the regression's residual covariance +
    ``diag(pol_var)`` (symmetric positive definite).
    """
    X, U_pol = _check_samples(X, U_pol, x_name="X", u_name="U_pol", extra_state=0)
    reg = _check_reg(reg)
    S, T, m = U_pol.shape
    n = X.shape[2]
    pol_var = as_array("pol_var", pol_var, shape=(m,))
    if (pol_var < 0).any():
        raise ValueError(f"pol_var must be >= 0, got {pol_var}")
    Z = np.swapaxes(X, 0, 1)
    Y = np.swapaxes(U_pol, 0, 1)
    if prior is None:
        _check_count(S, n, reg, "fit_policy_linearization (S samples)")
        niw = None
    else:
        niw = _prior_for(prior, np.concatenate([Z, Y], axis=2), "[x_t, u_pol_t] tuples")
    K, k, cov = _fit_joint(Z, Y, None, niw, reg, where="t")
    idx = np.arange(m)
    cov[:, idx, idx] += pol_var
    return np.ascontiguousarray(K), k, cov


def observe(sim, X: np.ndarray) -> np.ndarray:
    """The env's observations of states X (..., n), by its ``observation`` map (batched)."""
    if getattr(sim, "observation_is_state", False):
        return np.asarray(X, dtype=float)
    fn = getattr(sim, "observation", None)
    if not callable(fn):
        inner = sim.sim if isinstance(sim, CountedSimulator) else sim  # name the env's own
        raise ValueError(f"{type(inner).__name__} has no observation(x) map from states to "
                         "observations (give it one, batched: the observation its step returns "
                         "in state x); the network cannot be trained on it")
    X = np.asarray(X, dtype=float)
    flat = X.reshape(-1, X.shape[-1])
    out = np.asarray(fn(flat), dtype=float)
    if out.ndim != 2 or out.shape[0] != flat.shape[0]:  # a per-state map
        out = np.stack([np.asarray(fn(x), dtype=float) for x in flat])
    return out.reshape(X.shape[:-1] + (out.shape[-1],))
