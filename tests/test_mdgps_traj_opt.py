"""The C-step of MDGPS (algos/mdgps/traj_opt.py): KL target met through the dual, the LQR
solution under a loose constraint, no move under a tiny one, finite gains on random problems,
and marginals/expected cost against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gpslab.algos.lqr import time_varying_lqr
from gpslab.algos.mdgps.traj_opt import (
    CStepError,
    TrajInfo,
    c_step,
    expected_cost,
    forward_marginals,
    in_frame,
    kl_per_step,
)
from gpslab.lq import LinearGaussianController, LQApproximation


def linear_problem(seed: int, T: int = 12, n: int = 3, m: int = 2, noise: float = 1e-3,
                   luu_scale: float = 1.0):
    """A random stable linear system x' = A_t x + B_t u + w with quadratic cost about 0."""
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.1 * rng.standard_normal((T, n, n))
    B = 0.3 * rng.standard_normal((T, n, m))
    Q = np.eye(n)
    R = luu_scale * np.eye(m)
    cost = LQApproximation(
        x_ref=np.zeros((T + 1, n)), u_ref=np.zeros((T, m)), fx=A, fu=B,
        lx=np.zeros((T, n)), lu=np.zeros((T, m)), lxx=np.broadcast_to(Q, (T, n, n)).copy(),
        luu=np.broadcast_to(R, (T, m, m)).copy(), lux=np.zeros((T, m, n)), vx=np.zeros(n),
        vxx=10 * np.eye(n), l=np.zeros(T))
    W = noise * np.broadcast_to(np.eye(n), (T, n, n)).copy()
    info = TrajInfo(A.copy(), B.copy(), np.zeros((T, n)), W, np.zeros((T + 1, n)),
                    np.zeros((T, m)), cost, rng.standard_normal(n), 0.01 * np.eye(n))
    return info, A, B, Q, R


def reference(info, seed: int, var: float = 1.0):
    rng = np.random.default_rng(seed + 100)
    T, m = info.u_ref.shape
    n = info.x_ref.shape[1]
    K = 0.1 * rng.standard_normal((T, m, n))
    k = 0.2 * rng.standard_normal((T, m))
    return K, k, np.broadcast_to(var * np.eye(m), (T, m, m)).copy()


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("epsilon", [0.05, 0.5])
def test_kl_target_met_within_tolerance(seed, epsilon):
    info, *_ = linear_problem(seed)
    ref = reference(info, seed)
    res = c_step(info, ref, epsilon)
    got = kl_per_step(info, in_frame(res.controller, info), ref).mean()
    assert got == pytest.approx(res.kl, rel=1e-9)
    assert abs(got - epsilon) <= 0.1 * epsilon
    # the cost improves on the reference's and the constraint was what held it back
    assert expected_cost(info, *in_frame(res.controller, info)) < expected_cost(info, *ref)


def test_loose_constraint_reproduces_lqr():
    info, A, B, Q, R = linear_problem(3, noise=1e-9)
    res = c_step(info, reference(info, 3), epsilon=1e6)  # inactive: eta at its lower bound
    assert res.eta <= 1e-8 * 1.0001
    T = A.shape[0]  # thesis convention (no 1/2 factors): the same gains
    lqr = time_varying_lqr(A, B, np.broadcast_to(Q, (T, 3, 3)), np.broadcast_to(R, (T, 2, 2)),
                           10 * np.eye(3))
    np.testing.assert_allclose(res.controller.K, lqr.K, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(res.controller.k, 0.0, atol=1e-6)


def test_tiny_epsilon_barely_moves_the_controller():
    info, *_ = linear_problem(4)
    ref = reference(info, 4)
    res = c_step(info, ref, epsilon=1e-6)
    K, k, cov = in_frame(res.controller, info)
    far = in_frame(c_step(info, ref, epsilon=0.5).controller, info)
    moved = np.abs(far[0] - ref[0]).max()
    assert np.abs(K - ref[0]).max() < 0.02 * moved and np.abs(k - ref[1]).max() < 0.02 * np.abs(
        far[1] - ref[1]).max()
    np.testing.assert_allclose(cov, ref[2], atol=5e-3)


def test_marginals_and_expected_cost_match_monte_carlo():
    info, *_ = linear_problem(5, noise=1e-2)
    K, k, cov = reference(info, 5, var=0.1)
    mu, sigma = forward_marginals(info, K, k, cov)
    rng = np.random.default_rng(0)
    N, (T, m), n = 20000, info.u_ref.shape, info.x_ref.shape[1]
    x = rng.multivariate_normal(info.x0_mean, info.x0_cov, N)
    total = np.zeros(N)
    c = info.cost
    for t in range(T):  # an independent simulation of the same linear-Gaussian system
        u = x @ K[t].T + k[t] + rng.multivariate_normal(np.zeros(m), cov[t], N)
        if t == T // 2:
            np.testing.assert_allclose(x.mean(0), mu[t, :n], atol=4 * np.sqrt(sigma[t, 0, 0] / N) + 1e-3)
        total += 0.5 * np.einsum("bi,ij,bj->b", x, c.lxx[t], x) + 0.5 * np.einsum(
            "bi,ij,bj->b", u, c.luu[t], u)
        w = rng.multivariate_normal(np.zeros(n), info.dyn_cov[t], N)
        x = x @ info.fx[t].T + u @ info.fu[t].T + info.fc[t] + w
    total += 0.5 * np.einsum("bi,ij,bj->b", x, c.vxx, x)
    se = total.std() / np.sqrt(N)
    assert expected_cost(info, K, k, cov) == pytest.approx(total.mean(), abs=4 * se)


def test_in_frame_is_the_same_policy():
    info, *_ = linear_problem(6)
    rng = np.random.default_rng(1)
    T, m = info.u_ref.shape
    n = info.x_ref.shape[1]
    ctrl = LinearGaussianController(rng.standard_normal((T, m, n)), rng.standard_normal((T, m)),
                                    rng.standard_normal((T + 1, n)), rng.standard_normal((T, m)))
    K, k, _ = in_frame(ctrl, info)
    x = rng.standard_normal((T, n))
    direct = ctrl.mean(x, np.arange(T))
    np.testing.assert_allclose(info.u_ref + k + np.einsum("tmn,tn->tm", K, x - info.x_ref[:-1]),
                               direct, atol=1e-12)


def test_no_eta_gives_pd_quu_names_condition_and_step():
    info, *_ = linear_problem(7, luu_scale=-50.0)  # a cost that rewards large controls
    T, m = info.u_ref.shape
    n = info.x_ref.shape[1]
    ref = (np.zeros((T, m, n)), np.zeros((T, m)), np.broadcast_to(1e6 * np.eye(m), (T, m, m)))
    with pytest.raises(CStepError, match=r"condition 3: Q_uu is not positive definite at time step \d+"):
        c_step(info, ref, 0.1, eta_bounds=(1e-3, 1e2), condition=3)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), T=st.integers(1, 8), n=st.integers(1, 4),
       m=st.integers(1, 3), eps=st.floats(1e-3, 10.0))
def test_c_step_never_returns_nan_gains(seed, T, n, m, eps):
    info, *_ = linear_problem(seed, T=T, n=n, m=m)
    res = c_step(info, reference(info, seed), eps)
    for a in (res.controller.K, res.controller.k, res.controller.cov):
        assert np.all(np.isfinite(a))
    assert np.all(np.linalg.eigvalsh(res.controller.cov) > 0)


@pytest.mark.parametrize("gain", [1e4, 1e7])
def test_large_reference_gains_keep_quu_definite(gain):
    """A reference with huge gains on a state the dynamics hold still (a steep network's
    linearisation along an observation of tiny spread): the KL term's K' P K and -P K must not
    cancel into an indefinite Q_uu. The C-step meets its target, and with a tight constraint
    its controller acts as the reference."""
    info, *_ = linear_problem(11, T=10, n=6, m=3)
    T, m = info.u_ref.shape
    n = info.x_ref.shape[1]
    info.fx[:, 0, :] = info.fu[:, 0, :] = 0.0
    info.fx[:, 0, 0] = 1.0                    # x_0 stays where it is ...
    info.dyn_cov[:, 0, :] = info.dyn_cov[:, :, 0] = 0.0
    info.dyn_cov[:, 0, 0] = 1e-14
    info.x0_mean[0] = 0.0                     # ... at the reference, with a tiny spread
    info.x0_cov[0, :] = info.x0_cov[:, 0] = 0.0
    info.x0_cov[0, 0] = 1e-14
    rng = np.random.default_rng(5)
    Kr = 0.1 * rng.standard_normal((T, m, n))
    Kr[:, :, 0] = gain * rng.standard_normal((T, m))
    ref = (Kr, rng.standard_normal((T, m)), np.broadcast_to(1e-2 * np.eye(m), (T, m, m)).copy())
    res = c_step(info, ref, 0.05)
    assert abs(res.kl - 0.05) <= 0.1 * 0.05
    tight = c_step(info, ref, 1e-6)
    K, k, _ = in_frame(tight.controller, info)
    # (the gains on x_0 are free: a state without spread makes them cost no KL)
    np.testing.assert_allclose(K[:, :, 1:], Kr[:, :, 1:], atol=1e-2)
    np.testing.assert_allclose(k, ref[1], atol=1e-2)
