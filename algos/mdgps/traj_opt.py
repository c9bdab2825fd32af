"""The C-step of MDGPS: KL-constrained trajectory optimisation under fitted dynamics.

For one condition, with linear-Gaussian dynamics fitted from samples and the task cost
quadratised along the samples' mean, find the linear-Gaussian controller ``p`` that minimises
the expected cost subject to ``KL(p || p_ref) <= epsilon`` (Levine & Abbeel 2014, eq. 2-4;
in MDGPS the reference ``p_ref`` is the linearisation of the global policy, Montgomery &
Levine 2016). The constraint is handled through its Lagrange dual ``eta``: for a fixed eta the
minimiser is the LQ solution of the cost ``l / eta - log p_ref(u | x)`` (the shared backward
pass, :func:`gpslab.backward.backward_pass`, with the fitted dynamics' defect), a
maximum-entropy controller with covariance ``Q_uu^{-1}``; eta is found by a bracketing search
in log eta until the mean KL per step is within ``tol`` (10 %) of ``epsilon``.

Everything here works in deviations from the condition's reference ``(x_ref, u_ref)`` (the
mean sample trajectory, in the continuous chart of :func:`gpslab.algos.mdgps.dynamics.unwrap`):
``dx = x - x_ref``, ``du = u - u_ref``. Controllers are returned as
:class:`gpslab.lq.LinearGaussianController` about that reference.

Thesis note: Algorithm 3 writes the constraint on trajectory distributions,
``KL(p_i(tau) || p_hat_i(tau)) <= epsilon``; with shared dynamics this is the sum over t of the
expected per-step policy KL, which is what is computed here (``epsilon`` is given per step, as
cbfinn/gps's ``kl_step``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gpslab.algos.mdgps.dynamics import affine
from gpslab.backward import backward_pass
from gpslab.lq import LinearGaussianController, LQApproximation

__all__ = ["CStepError", "CStepResult", "TrajInfo", "c_step", "expected_cost", "forward_marginals",
           "s_step_targets",
           "in_frame", "kl_per_step", "step_change"]


class CStepError(RuntimeError):
    """No dual variable eta makes the KL-augmented Q_uu positive definite."""


@dataclasses.dataclass(eq=False)
class TrajInfo:
    """What the C-step knows about one condition: fitted dynamics, quadratic cost, start
    distribution, all in the continuous chart, about the reference ``(x_ref, u_ref)``.

    Attributes: ``fx`` (T, n, n), ``fu`` (T, n, m), ``fc`` (T, n), ``dyn_cov`` (T, n, n) (the
    fitted dynamics ``x' = fx x + fu u + fc + w`` in absolute coordinates, as
    :class:`~gpslab.algos.mdgps.dynamics.LinearGaussianDynamics`); ``x_ref`` (T+1, n),
    ``u_ref`` (T, m); ``cost`` an :class:`LQApproximation` holding the cost's expansion about
    the reference (its dynamics fields unused); ``x0_mean`` (n,), ``x0_cov`` (n, n); ``low``,
    ``high`` (m,) the control limits, or None.
    """

    fx: np.ndarray
    fu: np.ndarray
    fc: np.ndarray
    dyn_cov: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    cost: LQApproximation
    x0_mean: np.ndarray
    x0_cov: np.ndarray
    low: np.ndarray | None = None
    high: np.ndarray | None = None

    @property
    def horizon(self) -> int:
        return self.u_ref.shape[0]

    def deviation_dynamics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The dynamics in deviations from the reference, ``dx' = fx dx + fu du + fc``:
        ``fx`` (T, n, n), ``fu`` (T, n, m) and the defect ``fc`` (T, n) (the LQ record's)."""
        fc = affine(self.fx, self.fu, self.fc, self.x_ref[:-1], self.u_ref) - self.x_ref[1:]
        return np.ascontiguousarray(self.fx), np.ascontiguousarray(self.fu), fc


@dataclasses.dataclass(frozen=True)
class CStepResult:
    """A C-step's result: the controller, the dual variable, the mean KL per step reached and
    the number of eta values tried."""

    controller: LinearGaussianController
    eta: float
    kl: float
    iterations: int


def in_frame(ctrl: LinearGaussianController, info: TrajInfo, state_difference=None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ctrl`` as ``du = K dx + k (+ noise of cov)`` about ``info``'s reference: (K, k, cov),
    cov (T, m, m) (zeros for a deterministic controller)."""
    d = (lambda a, b: a - b) if state_difference is None else state_difference
    off = d(info.x_ref[:-1], ctrl.x_ref[:-1])  # (T, n)
    k = ctrl.u_ref + ctrl.k + np.einsum("tmn,tn->tm", ctrl.K, off) - info.u_ref
    m = ctrl.action_dim
    cov = ctrl.cov if ctrl.cov is not None else np.zeros((ctrl.horizon, m, m))
    return ctrl.K, k, cov


def forward_marginals(info: TrajInfo, K: np.ndarray, k: np.ndarray, cov: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """State-action marginals under the fitted dynamics of ``du = K dx + k + N(0, cov)``.

    Returns ``mu`` (T+1, n+m) and ``sigma`` (T+1, n+m, n+m) of ``(dx_t, du_t)`` (the control
    part of step T is zero).
    """
    T, m, n = K.shape
    fx, fu, fc = info.deviation_dynamics()
    mu = np.zeros((T + 1, n + m))
    sigma = np.zeros((T + 1, n + m, n + m))
    mx = info.x0_mean - info.x_ref[0]
    Sx = info.x0_cov
    for t in range(T):  # a recursion in t
        mu_u = K[t] @ mx + k[t]
        Sxu = Sx @ K[t].T
        Suu = K[t] @ Sx @ K[t].T + cov[t]
        mu[t, :n], mu[t, n:] = mx, mu_u
        sigma[t, :n, :n], sigma[t, :n, n:], sigma[t, n:, :n], sigma[t, n:, n:] = Sx, Sxu, Sxu.T, Suu
        F = np.concatenate([fx[t], fu[t]], axis=1)
        mx = F @ mu[t] + fc[t]
        Sx = F @ sigma[t] @ F.T + info.dyn_cov[t]
        Sx = 0.5 * (Sx + Sx.T)
    mu[T, :n], sigma[T, :n, :n] = mx, Sx
    return mu, sigma


def expected_cost(info: TrajInfo, K: np.ndarray, k: np.ndarray, cov: np.ndarray) -> float:
    """Expected cost of ``du = K dx + k + N(0, cov)`` in the quadratic model (the "Laplace"
    estimate of Montgomery & Levine's step-size rule)."""
    mu, sigma = forward_marginals(info, K, k, cov)
    c = info.cost
    n = info.x_ref.shape[1]
    T = info.horizon
    g = np.concatenate([c.lx, c.lu], axis=1)  # (T, n+m)
    H = np.zeros((T, g.shape[1], g.shape[1]))
    H[:, :n, :n], H[:, n:, n:], H[:, n:, :n] = c.lxx, c.luu, c.lux
    H[:, :n, n:] = np.swapaxes(c.lux, 1, 2)
    run = (c.l if c.l is not None else np.zeros(T)) + np.einsum("ti,ti->t", g, mu[:T]) \
        + 0.5 * np.einsum("ti,tij,tj->t", mu[:T], H, mu[:T]) \
        + 0.5 * np.einsum("tij,tji->t", H, sigma[:T])
    mx, Sx = mu[T, :n], sigma[T, :n, :n]
    fin = c.l_final + c.vx @ mx + 0.5 * mx @ c.vxx @ mx + 0.5 * np.trace(c.vxx @ Sx)
    return float(run.sum() + fin)


def step_change(prev_info: TrajInfo, prev_obj: float, pol: LinearGaussianController,
                new_obj: float) -> float:
    """Montgomery & Levine's step-size rule: the factor in [0.1, 5] that a condition's step
    multiplier is scaled by, from the improvement of the global policy that the previous
    model ``prev_info`` predicted and the one the new model sees (Laplace estimates,
    :func:`expected_cost`): ``predicted / (2 (predicted - actual))``, 0.1 when that is not
    finite. ``prev_obj`` is the expected cost of the previous linearisation under
    ``prev_info``, ``pol`` the new linearisation and ``new_obj`` its expected cost under the
    new model (the caller computes it once and keeps it as the next ``prev_obj``)."""
    pred_obj = expected_cost(prev_info, *in_frame(pol, prev_info))
    predicted, actual = prev_obj - pred_obj, prev_obj - new_obj
    mult = predicted / (2.0 * max(1e-4, predicted - actual))
    return float(np.clip(mult, 0.1, 5.0)) if np.isfinite(mult) else 0.1


def kl_per_step(info: TrajInfo, new: tuple, ref: tuple) -> np.ndarray:
    """``E_{x ~ p_new(x_t)} KL(p_new(u|x) || p_ref(u|x))`` per step (T,), both given as
    (K, k, cov) in the deviations of ``info`` (``ref``'s cov must be positive definite)."""
    K, k, cov = new
    Kr, kr, covr = ref
    T, m, n = K.shape
    mu, sigma = forward_marginals(info, K, k, cov)
    P = np.linalg.inv(covr)
    dK, dk = K - Kr, k - kr
    mx, Sx = mu[:T, :n], sigma[:T, :n, :n]
    dm = np.einsum("tmn,tn->tm", dK, mx) + dk
    quad = np.einsum("ti,tij,tj->t", dm, P, dm) \
        + np.einsum("tij,tjk,tki->t", np.swapaxes(dK, 1, 2) @ P, dK, Sx)
    _, logdet_r = np.linalg.slogdet(covr)
    _, logdet_n = np.linalg.slogdet(cov)
    kl = 0.5 * (np.einsum("tij,tji->t", P, cov) + quad - m + logdet_r - logdet_n)
    return np.maximum(kl, 0.0)


def _augmented_lq(info: TrajInfo, ref: tuple, eta: float) -> LQApproximation:
    """The LQ problem of cost ``l / eta - log p_ref(u | x)`` (1/2 convention), written in the
    control relative to the reference, ``v = du - (Kr dx + kr)``.

    Substituting ``du = v + Kr dx + kr`` is exact: ``-log p_ref`` becomes ``1/2 v' P v`` (no
    cross terms), the dynamics ``dx' = (fx + fu Kr) dx + fu v + (fc + fu kr)``, and the cost's
    expansion picks up the reference's gains. In the plain form the KL term's ``Kr' P Kr`` and
    ``-P Kr`` cancel in the value function (analytically ``V = 0`` as eta grows); with a
    network's large gains that cancellation left ``Q_uu`` indefinite in floating point. Here
    the limit is exact: ``Q_uu = P``. ``u_ref`` is the reference's mean control, so the box
    limits act on the absolute control as before."""
    Kr, kr, covr = ref
    c = info.cost
    P = np.linalg.inv(covr)  # (T, m, m)
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    fx, fu, fc = info.deviation_dynamics()
    KrT = np.swapaxes(Kr, 1, 2)
    luu_kr = np.einsum("tij,tj->ti", c.luu, kr)
    luu_Kr = c.luu @ Kr  # (T, m, n)
    lux_v = c.lux + luu_Kr
    lxx = c.lxx + KrT @ luu_Kr + KrT @ c.lux + np.swapaxes(c.lux, 1, 2) @ Kr
    lx = c.lx + np.einsum("tmn,tm->tn", Kr, c.lu + luu_kr) \
        + np.einsum("tmn,tm->tn", c.lux, kr)
    return LQApproximation(
        x_ref=info.x_ref, u_ref=info.u_ref + kr, fx=fx + fu @ Kr, fu=fu,
        fc=fc + np.einsum("tnm,tm->tn", fu, kr),
        lx=lx / eta, lu=(c.lu + luu_kr) / eta,
        lxx=0.5 * (lxx + np.swapaxes(lxx, 1, 2)) / eta, luu=c.luu / eta + P,
        lux=lux_v / eta, vx=c.vx / eta, vxx=c.vxx / eta)


def _solve(info: TrajInfo, ref: tuple, eta: float):
    """(K, k, cov, first non-PD step or -1) of the KL-augmented LQ problem at ``eta``."""
    lq = _augmented_lq(info, ref, eta)
    m = info.u_ref.shape[1]
    inf = np.full(m, np.inf)
    low = -inf if info.low is None else info.low
    high = inf if info.high is None else info.high
    res = backward_pass(lq, 1e-12, low, high, mode="boxqp")
    if res.fail_t >= 0:
        return None, res.fail_t
    eig = np.linalg.eigvalsh(res.Quu)[:, 0]
    bad = np.flatnonzero(~(eig > 1e-12 * np.maximum(1.0, np.abs(res.Quu).max(axis=(1, 2)))))
    if bad.size:
        return None, int(bad[-1])
    cov = np.linalg.inv(res.Quu)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    Kr, kr, _ = ref
    return (res.K + Kr, res.k + kr, cov), -1


def c_step(info: TrajInfo, ref: tuple, epsilon: float, *, eta: float = 1.0,
           eta_bounds: tuple[float, float] = (1e-8, 1e16), tol: float = 0.1,
           max_iter: int = 60, condition: int = 0) -> CStepResult:
    """Minimise expected cost s.t. mean-per-step ``KL(p || p_ref) <= epsilon`` (see module).

    ``ref`` is (K, k, cov) of the reference controller in ``info``'s deviations (e.g. from
    :func:`in_frame`); ``eta`` the starting dual variable (the previous iteration's). The KL is
    "converged" within ``tol * epsilon`` of epsilon, or below it at the smallest eta (the
    constraint is not active). Raises :class:`CStepError` naming the condition and time step
    when even the largest eta leaves Q_uu indefinite.
    """
    if not epsilon > 0:
        raise ValueError(f"epsilon must be > 0, got {epsilon!r}")
    lo_b, hi_b = eta_bounds
    eta = float(np.clip(eta, lo_b, hi_b))
    lo, hi = lo_b, hi_b  # eta bracket: KL(lo) > target >= KL(hi)
    best = None  # the feasible solution whose KL is nearest the target from below (or any)
    tried = 0
    for _ in range(max_iter):
        tried += 1
        sol, bad_t = _solve(info, ref, eta)
        if sol is None:  # Q_uu not positive definite: the cost term dominates, raise eta
            if eta >= hi_b:
                raise CStepError(f"condition {condition}: Q_uu is not positive definite at time "
                                 f"step {bad_t} even at eta = {eta:.3g}; the fitted dynamics "
                                 "or the cost's curvature are degenerate there")
            lo = max(lo, eta)
            eta = min(hi_b, eta * 10.0 if hi >= hi_b else np.sqrt(eta * hi))
            continue
        kl = float(kl_per_step(info, sol, ref).mean())
        ok = kl <= (1 + tol) * epsilon
        if best is None or (ok and (best[2] > (1 + tol) * epsilon or kl > best[2])) \
                or (not ok and best[2] > (1 + tol) * epsilon and kl < best[2]):
            best = (sol, eta, kl)
        if abs(kl - epsilon) <= tol * epsilon or (kl < epsilon and eta <= lo_b * (1 + 1e-9)):
            best = (sol, eta, kl)
            break
        if kl > epsilon:  # too far from the reference: more weight on the KL term
            lo = eta
            eta = eta * 10.0 if hi >= hi_b else np.sqrt(eta * hi)
        else:
            hi = eta
            eta = eta / 10.0 if lo <= lo_b else np.sqrt(eta * lo)
        eta = float(np.clip(eta, lo_b, hi_b))
    if best is None:
        raise CStepError(f"condition {condition}: no eta in [{lo_b:g}, {hi_b:g}] gave a "
                         "positive definite Q_uu")
    (K, k, cov), eta, kl = best
    ctrl = LinearGaussianController(K, k, info.x_ref, info.u_ref, cov)
    return CStepResult(ctrl, float(eta), kl, tried)


def s_step_targets(controllers: list[LinearGaussianController], X: np.ndarray, cs: np.ndarray,
                   state_difference=None, *, refs: list[LinearGaussianController] | None = None,
                   own: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """What the S-step fits the network to at sampled states: the new controllers' means and
    precisions.

    X (R, T, n) the rows' states (t < T) in the controllers' chart, ``cs`` (R,) each row's
    condition. With ``refs`` (the C-step's references, the network's linearisations) and
    ``own`` (R, T, m) the network's own actions there, the targets are ``own + (mu_new(x) -
    mu_ref(x))`` (``s_step_targets="residual"``). Returns targets (R, T, m) (control units) and
    precisions (R, T, m, m)."""
    R, T = X.shape[:2]
    m = controllers[0].u_ref.shape[-1]
    targets, prec, times = np.empty((R, T, m)), np.empty((R, T, m, m)), np.arange(T)
    for r, c in enumerate(cs):
        targets[r] = controllers[c].mean(X[r], times, state_difference)
        if refs is not None:
            targets[r] += own[r] - refs[c].mean(X[r], times, state_difference)
        prec[r] = controllers[c].inv_cov
    return targets, prec
