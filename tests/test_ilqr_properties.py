"""Property tests of iLQR over random linear-quadratic problems: cost weights spanning
1e-8..1e8, random dynamics, horizons and initial states, with and without control limits.

iLQR never returns NaN/inf gains or trajectories, never ends worse than it started, and on an
LQ problem without limits, with the gradient stop off, it reaches the optimum of the stacked
least-squares problem (an independent reference: one linear solve over all controls at once).
This found the box QP's absolute gradient tolerance (1e-10, Tassa's): below it the QP returned
its warm start, so that with weights of 1e-7 iLQR stopped before its first step, 40 % above
the optimum; the tolerance is now relative to the QP's gradient. The gradient stop
(``tol_grad``, Tassa's ``max |k| / (|u| + 1)``) stays in control units by design: with
controls of 1e-3 the default stop comes while they are still 1e-4 from the optimum, which is
why it is off here."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from linear_system import ExactLinearSim as LinearSim  # tests/ is on sys.path
from linear_system import Quadratic, spd

from gpslab.algos import ILQR


def stacked_optimum(sim, x0, T):
    """The optimal cost and controls (T, m) by one solve over all controls: x = Sx x0 + Su U."""
    A, B, c = sim.A, sim.B, sim.cost
    n, m = B.shape
    Sx = np.zeros(((T + 1) * n, n))
    Su = np.zeros(((T + 1) * n, T * m))
    Sx[:n] = np.eye(n)
    for t in range(T):
        r, rn = slice(t * n, (t + 1) * n), slice((t + 1) * n, (t + 2) * n)
        Sx[rn] = A @ Sx[r]
        Su[rn] = A @ Su[r]
        Su[rn, t * m:(t + 1) * m] = B
    Qb = np.kron(np.eye(T + 1), c.Q)
    Qb[-n:, -n:] = c.Qf
    H = Su.T @ Qb @ Su + np.kron(np.eye(T), c.R)
    h = Su.T @ Qb @ (Sx @ x0)
    U = -np.linalg.lstsq(H, h, rcond=None)[0]  # H may be near singular (m > n, tiny R)
    x = (Sx @ x0 + Su @ U).reshape(T + 1, n)
    return float(c.total(x[None], U.reshape(1, T, m))[0]), U.reshape(T, m)


PROBLEMS = dict(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), m=st.integers(1, 3),
                log_q=st.floats(-8, 8), log_r=st.floats(-8, 8), T=st.integers(2, 30),
                log_x=st.floats(-3, 3))


def _problem(seed, n, m, log_q, log_r, T, log_x, limit=np.inf):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= rng.uniform(0.5, 1.3) / max(1e-12, np.max(np.abs(np.linalg.eigvals(A))))
    B = rng.standard_normal((n, m))
    Q = spd(rng, n, 10.0 ** log_q)
    sim = LinearSim(A, B, Quadratic(Q, spd(rng, m, 10.0 ** log_r), 10.0 * Q), limit)
    x0 = 10.0 ** log_x * rng.standard_normal(n)
    return sim, x0


def _finite(model):
    for a in (model.K, model.k, model.x_bar, model.u_bar):
        assert np.all(np.isfinite(a)), a
    assert np.isfinite(model.cost)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**PROBLEMS)
def test_ilqr_reaches_the_lq_optimum_at_every_scale(seed, n, m, log_q, log_r, T, log_x):
    sim, x0 = _problem(seed, n, m, log_q, log_r, T, log_x)
    model = ILQR(sim, horizon=T, x0=x0, max_iter=200, tol_grad=0.0, tol=1e-10).learn()
    _finite(model)
    best, _ = stacked_optimum(sim, x0, T)
    assert model.converged and model.cost <= model.cost_init * (1 + 1e-12)
    # the optimum to 1e-6 of what the start leaves to gain, or to 100 tol * |J| (the stop rule
    # compares an iteration's improvement with tol * |J|)
    tol = model.settings.tol
    assert model.cost - best <= 1e-6 * (model.cost_init - best) + 100 * tol * abs(best), \
        (model.stop_reason, model.cost, best, model.cost_init)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**PROBLEMS, limit=st.floats(1e-3, 10.0))
def test_ilqr_with_control_limits_never_returns_nan(seed, n, m, log_q, log_r, T, log_x, limit):
    sim, x0 = _problem(seed, n, m, log_q, log_r, T, log_x, limit)
    model = ILQR(sim, horizon=T, x0=x0, max_iter=50).learn()
    _finite(model)
    assert model.cost <= model.cost_init * (1 + 1e-12)
    assert np.all(model.u_bar >= sim.action_low) and np.all(model.u_bar <= sim.action_high)
    a, _ = model.predict(x0)  # the policy is a state feedback on this simulator's states
    assert np.all(np.isfinite(a))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**PROBLEMS, r_sign=st.sampled_from([0.0, -1.0]), limit=st.floats(1e-2, 10.0),
       rank_deficient=st.booleans())
def test_singular_or_indefinite_q_uu_is_repaired(seed, n, m, log_q, log_r, T, log_x, r_sign,
                                                 limit, rank_deficient):
    """R = 0 (Q_uu singular where B is rank-deficient) or R negative definite (Q_uu indefinite
    wherever the dynamics do not make up for it): the regularisation repairs it, the result
    is finite, within the limits and no worse than the start."""
    sim, x0 = _problem(seed, n, m, log_q, log_r, T, log_x, limit)
    sim.cost.R = r_sign * 10.0 ** log_r * np.eye(m)
    if rank_deficient:
        sim.B[:, -1] = 0.0  # the last control does nothing
    model = ILQR(sim, horizon=T, x0=x0, max_iter=50).learn()
    _finite(model)
    assert model.cost <= model.cost_init * (1 + 1e-12) + 1e-300
    assert np.all(model.u_bar >= sim.action_low) and np.all(model.u_bar <= sim.action_high)
