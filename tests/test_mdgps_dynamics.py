"""MDGPS dynamics fit and priors (gpslab.algos.mdgps.dynamics / .prior) against independent
references: the true system the samples came from (tolerances from the sample size), numpy's
least squares, numpy's moments of the prior's points, repeated rows for weights, and the
pendulum's own wrapped difference for the chart."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import gpslab  # noqa: F401  (registers the gpslab/ envs)
from gpslab.algos.mdgps.dynamics import (
    GMMPrior,
    LinearGaussianDynamics,
    fit_dynamics,
    fit_linear_gaussian,
    fit_policy_linearization,
    policy_tuples,
    transition_tuples,
    unwrap,
)
from gpslab.validation import wrap_angle


# -- a known time-varying linear-Gaussian system ------------------------------------------------
def make_system(rng, n, m, T, *, drift=0.3, noise=0.1):
    """F (T, n, n+m) = [fx | fu], a common stable part + a drift growing with t; fc (T, n);
    W (T, n, n)."""
    A = np.eye(n) + 0.2 * rng.normal(size=(n, n)) / np.sqrt(n)
    B = 0.5 * rng.normal(size=(n, m))
    F0 = np.concatenate([A, B], axis=1)
    dF = rng.normal(size=(n, n + m))
    F = np.stack([F0 + drift * t / max(T - 1, 1) * dF for t in range(T)])
    fc = 0.3 * rng.normal(size=(T, n))
    L = noise * (np.eye(n) + 0.3 * np.tril(rng.normal(size=(T, n, n)), -1))
    W = L @ np.swapaxes(L, 1, 2)
    return F, fc, W


def rollout(rng, F, fc, W, S, *, x0=None, gain=None, u_scale=1.0):
    """S samples of the system under u = gain x + N(0, u_scale^2): X (S, T+1, n), U (S, T, m)."""
    T, n, nm = F.shape
    m = nm - n
    L = np.linalg.cholesky(W)
    X = np.zeros((S, T + 1, n))
    X[:, 0] = rng.normal(size=(S, n)) if x0 is None else x0
    U = np.zeros((S, T, m))
    for t in range(T):
        U[:, t] = u_scale * rng.normal(size=(S, m))
        if gain is not None:
            U[:, t] += X[:, t] @ gain.T
        XU = np.concatenate([X[:, t], U[:, t]], axis=1)
        X[:, t + 1] = XU @ F[t].T + fc[t] + rng.normal(size=(S, n)) @ L[t].T
    return X, U


def test_fit_dynamics_recovers_a_known_system_within_its_standard_errors():
    rng = np.random.default_rng(0)
    n, m, T, S = 3, 2, 4, 4000
    F, fc, W = make_system(rng, n, m, T)
    X, U = rollout(rng, F, fc, W, S)
    dyn = fit_dynamics(X, U)
    assert dyn.fx.shape == (T, n, n) and dyn.fu.shape == (T, n, m) and dyn.fc.shape == (T, n)
    assert dyn.dyn_cov.shape == (T, n, n)
    fitted = np.concatenate([dyn.fx, dyn.fu], axis=2)
    for t in range(T):
        Z = np.concatenate([X[:, t], U[:, t]], axis=1)
        mz, Czz = Z.mean(0), np.cov(Z.T, bias=True)
        Ci = np.linalg.inv(Czz)
        w = np.diag(W[t])
        # OLS standard errors: var(F_ij) = W_ii (Czz^-1)_jj / S, var(f_i) = W_ii (1 + mz' Czz^-1 mz) / S
        se_F = np.sqrt(np.outer(w, np.diag(Ci)) / S)
        se_f = np.sqrt(w * (1 + mz @ Ci @ mz) / S)
        # sample covariance: var(W_ij) = (W_ii W_jj + W_ij^2) / S
        se_W = np.sqrt((np.outer(w, w) + W[t] ** 2) / S)
        assert np.all(np.abs(fitted[t] - F[t]) < 5 * se_F), t
        assert np.all(np.abs(dyn.fc[t] - fc[t]) < 5 * se_f), t
        assert np.all(np.abs(dyn.dyn_cov[t] - W[t]) < 5 * se_W + 1e-6), t
    # and the record's prediction is the fitted mean
    pred = dyn.predict(X[:, :-1], U)
    assert np.allclose(pred[:, 1], X[:, 1] @ dyn.fx[1].T + U[:, 1] @ dyn.fu[1].T + dyn.fc[1])


@pytest.mark.parametrize("S", [9, 50])
def test_fit_dynamics_without_prior_is_least_squares(S):
    rng = np.random.default_rng(S)
    n, m, T = 3, 2, 5
    F, fc, W = make_system(rng, n, m, T)
    X, U = rollout(rng, F, fc, W, S)
    dyn = fit_dynamics(X, U, reg=0.0)
    for t in range(T):
        Z1 = np.concatenate([X[:, t], U[:, t], np.ones((S, 1))], axis=1)
        coef = np.linalg.lstsq(Z1, X[:, t + 1], rcond=None)[0]          # (n+m+1, n)
        res = X[:, t + 1] - Z1 @ coef
        np.testing.assert_allclose(dyn.fx[t], coef[:n].T, rtol=0, atol=1e-10)
        np.testing.assert_allclose(dyn.fu[t], coef[n:-1].T, rtol=0, atol=1e-10)
        np.testing.assert_allclose(dyn.fc[t], coef[-1], rtol=0, atol=1e-10)
        np.testing.assert_allclose(dyn.dyn_cov[t], res.T @ res / S, rtol=0, atol=1e-10)


def test_weighted_fit_is_weighted_least_squares_and_repeating_rows():
    rng = np.random.default_rng(1)
    N, dz, dy = 30, 4, 2
    Z = rng.normal(size=(N, dz))
    Y = Z @ rng.normal(size=(dz, dy)) + 0.1 * rng.normal(size=(N, dy)) + 1.0
    counts = rng.integers(1, 4, size=N)
    F, f, cov = fit_linear_gaussian(Z, Y, reg=0.0, weights=counts)
    sw = np.sqrt(counts)[:, None]
    coef = np.linalg.lstsq(np.c_[Z, np.ones(N)] * sw, Y * sw, rcond=None)[0]
    np.testing.assert_allclose(F, coef[:-1].T, atol=1e-10)
    np.testing.assert_allclose(f, coef[-1], atol=1e-10)
    F2, f2, cov2 = fit_linear_gaussian(np.repeat(Z, counts, 0), np.repeat(Y, counts, 0), reg=0.0)
    np.testing.assert_allclose(F, F2, atol=1e-10)
    np.testing.assert_allclose(cov, cov2, atol=1e-10)


def test_fit_dynamics_is_the_per_step_fit_batched():
    """fit_dynamics (all steps in one solve) equals fit_linear_gaussian step by step, with a prior."""
    rng = np.random.default_rng(2)
    n, m, T, S = 2, 1, 6, 4
    F, fc, W = make_system(rng, n, m, T)
    prior = GMMPrior(max_clusters=3, min_samples_per_cluster=10, seed=0)
    X0, U0 = rollout(rng, F, fc, W, 10)
    prior.update(transition_tuples(X0, U0), 10)
    X, U = rollout(rng, F, fc, W, S)
    dyn = fit_dynamics(X, U, prior=prior)
    for t in range(T):
        Z = np.concatenate([X[:, t], U[:, t]], axis=1)
        F_t, f, cov = fit_linear_gaussian(Z, X[:, t + 1], prior=prior)
        np.testing.assert_allclose(dyn.fx[t], F_t[:, :n], atol=1e-10)
        np.testing.assert_allclose(dyn.fu[t], F_t[:, n:], atol=1e-10)
        np.testing.assert_allclose(dyn.fc[t], f, atol=1e-10)
        np.testing.assert_allclose(dyn.dyn_cov[t], cov, atol=1e-12)


# -- the prior ----------------------------------------------------------------------------------
def prior_error(seed: int) -> tuple[float, float]:
    """Relative [fx | fu] error with and without the GMM prior, S = 3 < n + m + 1 = 7 samples per step,
    the prior holding the tuples of earlier MDGPS-like iterations (other controllers, same system)."""
    rng = np.random.default_rng(seed)
    n, m, T = 4, 2, 20
    F, fc, W = make_system(rng, n, m, T, drift=0.1, noise=0.05)
    prior = GMMPrior(max_clusters=4, min_samples_per_cluster=20, max_samples=20, seed=seed)
    for _ in range(8):
        gain = 0.3 * rng.normal(size=(m, n))
        Xi, Ui = rollout(rng, F, fc, W, 5, gain=gain)
        prior.update(transition_tuples(Xi, Ui), 5)
    X, U = rollout(rng, F, fc, W, 3, gain=0.3 * rng.normal(size=(m, n)))
    norm = np.linalg.norm(F, axis=(1, 2))
    err = {}
    for name, p in (("prior", prior), ("none", None)):
        dyn = fit_dynamics(X, U, prior=p)
        fitted = np.concatenate([dyn.fx, dyn.fu], axis=2)
        err[name] = float(np.mean(np.linalg.norm(fitted - F, axis=(1, 2)) / norm))
    return err["prior"], err["none"]


def test_gmm_prior_beats_no_prior_with_few_samples():
    errs = np.array([prior_error(seed) for seed in range(3)])
    with_prior, without = errs.mean(axis=0)
    assert with_prior < 0.5 * without, errs
    assert with_prior < 0.35, errs


def test_prior_strength_interpolates_between_least_squares_and_the_prior():
    """strength -> 0: least squares of the data; strength -> inf: the conditional of the prior's
    Gaussian (one component: numpy's moments of the prior's points)."""
    rng = np.random.default_rng(3)
    dz, dy, N = 3, 2, 12
    A = rng.normal(size=(dy, dz))
    Zp = rng.normal(size=(400, dz))
    Yp = Zp @ A.T + 0.1 * rng.normal(size=(400, dy))
    P = np.c_[Zp, Yp]
    Z = rng.normal(size=(N, dz)) + 0.5
    Y = Z @ (A + 0.5).T + 0.1 * rng.normal(size=(N, dy))
    out = {}
    for s in (1e-9, 1e9):
        prior = GMMPrior(max_clusters=1, strength=s, seed=0, reg_covar=1e-12)
        prior.update(P, 10)
        out[s] = fit_linear_gaussian(Z, Y, prior=prior, reg=0.0)
    coef = np.linalg.lstsq(np.c_[Z, np.ones(N)], Y, rcond=None)[0]
    np.testing.assert_allclose(out[1e-9][0], coef[:-1].T, atol=1e-6)
    C = np.cov(P.T, bias=True)
    F_prior = C[dz:, :dz] @ np.linalg.inv(C[:dz, :dz])
    np.testing.assert_allclose(out[1e9][0], F_prior, atol=1e-6)
    np.testing.assert_allclose(out[1e9][2], C[dz:, dz:] - F_prior @ C[:dz, dz:], atol=1e-6)


def test_niw_fit_is_least_squares_on_the_data_pooled_with_pseudo_points():
    """A prior (mu0, Phi, m = n0 = M) whose Phi is the scatter of M pseudo-points with mean mu0
    is exactly those points added to the data (the covariance of the union, its between-means
    term included): F and cov are the pooled least squares; f keeps the data's own mean."""
    rng = np.random.default_rng(9)
    dz, dy, N, M = 3, 2, 6, 9
    Z = rng.normal(size=(N, dz)) + 2.0
    Y = Z @ rng.normal(size=(dz, dy)) + 0.2 * rng.normal(size=(N, dy))
    P0 = rng.normal(size=(M, dz + dy)) * 1.5 - 1.0
    mu0 = P0.mean(0)
    Phi = (P0 - mu0).T @ (P0 - mu0)
    F, f, cov = fit_linear_gaussian(Z, Y, prior=(mu0, Phi, M, M), reg=0.0)
    Zp, Yp = np.r_[Z, P0[:, :dz]], np.r_[Y, P0[:, dz:]]
    coef = np.linalg.lstsq(np.c_[Zp, np.ones(N + M)], Yp, rcond=None)[0]
    res = Yp - np.c_[Zp, np.ones(N + M)] @ coef
    np.testing.assert_allclose(F, coef[:-1].T, atol=1e-10)
    np.testing.assert_allclose(cov, res.T @ res / (N + M), atol=1e-10)
    np.testing.assert_allclose(f, Y.mean(0) - F @ Z.mean(0), atol=1e-10)


def test_prior_weights_components_by_the_query_points_responsibilities():
    """Two separated blobs, K = 2: queried at one blob the prior is that blob's moments; queried
    at both equally, the moments of their union (between-component term included)."""
    rng = np.random.default_rng(10)
    A = rng.normal(size=(100, 3)) @ np.diag([1.0, 0.5, 2.0]) + [-20.0, 0.0, 5.0]
    B = rng.normal(size=(100, 3)) @ rng.normal(size=(3, 3)) + [20.0, 3.0, -5.0]
    prior = GMMPrior(max_clusters=2, min_samples_per_cluster=100, seed=0)
    prior.update(np.r_[A, B], 20)
    assert prior.n_components == 2
    for query, ref in ((B[:5], B), (np.r_[A[:4], B[:4]], np.r_[A, B])):
        mu0, Phi, m, n0 = prior.eval(query)
        C = np.cov(ref.T, bias=True)
        np.testing.assert_allclose(mu0, ref.mean(0), atol=1e-6)
        np.testing.assert_allclose(Phi / n0, C, atol=1e-4 * np.abs(C).max())


def test_warm_start_continues_from_the_previous_mixture():
    """Refitting converged data warm-starts at EM's fixed point: it stays there (in the points'
    own units, columns of very different scales)."""
    rng = np.random.default_rng(11)
    P = np.r_[rng.normal(size=(150, 3)), rng.normal(size=(150, 3)) + 4] * [1.0, 100.0, 0.01]
    prior = GMMPrior(max_clusters=3, min_samples_per_cluster=100, max_iter=1000, tol=1e-12,
                     seed=0)
    prior.update(P, 10)
    assert not prior.warm_started and prior.converged
    means, covs = prior.means.copy(), prior.covariances.copy()
    prior.update(P, 10, replace=True)
    assert prior.warm_started and prior.n_iter <= 2
    np.testing.assert_allclose(prior.means, means, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(prior.covariances, covs, rtol=1e-5, atol=1e-12)


def test_one_component_prior_is_the_points_moments_scaled_by_strength():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(200, 5)) * [1.0, 10.0, 0.01, 1.0, 3.0] + 7.0
    prior = GMMPrior(max_clusters=5, min_samples_per_cluster=1000, strength=2.5, seed=0)
    prior.update(P, 4)
    assert prior.n_components == 1
    mu0, Phi, m, n0 = prior.eval(P[:7])
    assert m == n0 == 2.5
    np.testing.assert_allclose(mu0, P.mean(0), rtol=1e-10)
    # reg_covar is relative to each dimension's variance (EM runs on standardised points)
    C = np.cov(P.T, bias=True)
    np.testing.assert_allclose(Phi / n0, C + 1e-6 * np.diag(np.diag(C)), rtol=1e-8,
                               atol=1e-12 * np.abs(C).max())


def test_gmm_prior_keeps_the_newest_trajectories_and_is_reproducible():
    rng = np.random.default_rng(5)
    T, d = 10, 3
    batches = [rng.normal(size=(4 * T, d)) + 3 * i for i in range(3)]
    prior = GMMPrior(max_clusters=5, min_samples_per_cluster=20, max_samples=7, seed=11)
    twin = GMMPrior(max_clusters=5, min_samples_per_cluster=20, max_samples=7, seed=11)
    for b in batches:
        prior.update(b, 4)
        twin.update(b, 4)
    assert prior.n_trajectories == 7
    np.testing.assert_array_equal(prior.points, np.concatenate(batches)[-7 * T:])
    assert prior.n_components == 70 // 20 == 3
    assert prior.warm_started          # K was 2 after the first batch, 3 after the second and third
    q = rng.normal(size=(6, 4, d)) + 3
    for a, b in zip(prior.eval(q), twin.eval(q)):
        np.testing.assert_array_equal(a, b)
    mu0, Phi, m, n0 = prior.eval(q)
    assert mu0.shape == (6, d) and Phi.shape == (6, d, d)
    np.testing.assert_array_equal(Phi, np.swapaxes(Phi, 1, 2))
    assert np.linalg.eigvalsh(Phi).min() > 0
    single = prior.eval(q[2])
    np.testing.assert_allclose(single[0], mu0[2], atol=1e-12)
    np.testing.assert_allclose(single[1], Phi[2], atol=1e-12)
    # more trajectories at once than are kept: only the newest max_samples stay
    prior.update(np.concatenate(batches), 12)
    np.testing.assert_array_equal(prior.points, np.concatenate(batches)[-7 * T:])
    # replace: a policy prior's re-evaluated data set
    prior.update(batches[0], 4, replace=True)
    np.testing.assert_array_equal(prior.points, batches[0])


def test_prior_state_restores_the_mixture_bit_for_bit_without_storing_precisions():
    """A checkpoint keeps weights, means and covariances only; the restored mixture has the
    fitted one's precisions to the bit, evaluates the same and warm-starts the same."""
    rng = np.random.default_rng(8)
    batches = [rng.normal(size=(5 * 12, 6)) @ rng.normal(size=(6, 6)) + i for i in range(3)]
    kw = dict(max_clusters=3, min_samples_per_cluster=15, max_samples=8, seed=4)
    prior = GMMPrior(**kw)
    for b in batches[:2]:
        prior.update(b, 5)
    arrays, meta = prior.state("p.")
    assert not any("precision" in k for k in arrays)
    twin = GMMPrior(**kw)
    twin.restore(arrays, meta, "p.")
    np.testing.assert_array_equal(twin._gmm.precisions_cholesky_, prior._gmm.precisions_cholesky_)
    np.testing.assert_array_equal(twin._gmm.precisions_, prior._gmm.precisions_)
    q = rng.normal(size=(4, 3, 6))
    for a, b in zip(prior.eval(q), twin.eval(q)):
        np.testing.assert_array_equal(a, b)
    prior.update(batches[2], 5)
    twin.update(batches[2], 5)
    assert twin.warm_started and twin.n_iter == prior.n_iter
    np.testing.assert_array_equal(twin.covariances, prior.covariances)


# -- the chart ----------------------------------------------------------------------------------
def pendulum_crossing(S=20, T=60, seed=0):
    """Pendulum rollouts through upright with theta_dot > 0: each crosses +-pi once."""
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=T, max_torque=5.0)
    sim = env.unwrapped
    rng = np.random.default_rng(seed)
    X = np.zeros((S, T + 1, 2))
    X[:, 0] = [np.pi - 0.2, 2.0] + rng.uniform(-0.05, 0.05, size=(S, 2))
    U = rng.normal(size=(S, T, 1))
    for t in range(T):
        X[:, t + 1] = sim.step_state(X[:, t], U[:, t])
    return sim, X, U


def test_unwrap_gives_a_continuous_chart_and_a_fit_as_good_as_without_crossing():
    sim, X, U = pendulum_crossing()
    assert (X[:, :, 0] < 0).any() and (X[:, :, 0] > 3).any()          # it does cross
    assert np.abs(np.diff(X[:, :, 0], axis=1)).max() > 6              # as a jump in raw data
    Xu = unwrap(X, sim.state_difference)
    assert np.abs(np.diff(Xu[:, :, 0], axis=1)).max() < 0.1           # continuous
    np.testing.assert_allclose(wrap_angle(Xu[:, :, 0]), X[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(Xu[:, :, 1], X[:, :, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(unwrap(X[3], sim.state_difference, anchor=X[0, 0]), Xu[3], atol=1e-12)

    def wrapped_error(X_chart, offset=0.0):
        dyn = fit_dynamics(X_chart, U)
        pred = dyn.predict(X_chart[:, :-1], U)
        pred[..., 0] += offset
        return np.sqrt(np.mean(sim.state_difference(pred, X[:, 1:]) ** 2, axis=(0, 2)))   # (T,)

    # the same motion in a chart centred upright never crosses +-pi: the reference
    Xc = X.copy()
    Xc[:, :, 0] = wrap_angle(X[:, :, 0] - np.pi)
    assert np.abs(Xc[:, :, 0]).max() < 2.0
    e_unwrapped, e_centred, e_raw = wrapped_error(Xu), wrapped_error(Xc, np.pi), wrapped_error(X)
    np.testing.assert_allclose(e_unwrapped, e_centred, rtol=1e-6, atol=1e-9)
    assert e_unwrapped.max() < 1e-3
    assert e_raw.max() > 100 * e_unwrapped.max()                    # what unwrapping prevents


def test_unwrap_is_the_identity_for_plain_subtraction():
    X = np.random.default_rng(6).normal(size=(3, 5, 2)) * 4
    np.testing.assert_array_equal(unwrap(X, None), X)
    np.testing.assert_allclose(unwrap(X, np.subtract), X, atol=1e-12)


# -- policy linearisation -----------------------------------------------------------------------
def test_policy_linearization_recovers_a_linear_policy_and_its_variance():
    rng = np.random.default_rng(7)
    S, T, n, m = 30, 5, 4, 2
    K = rng.normal(size=(T, m, n))
    k = rng.normal(size=(T, m))
    X = rng.normal(size=(S, T, n)) + 1.0
    U_pol = np.einsum("tij,stj->sti", K, X) + k
    pol_var = np.array([0.3, 0.05])
    Kh, kh, Sig = fit_policy_linearization(X, U_pol, pol_var)
    assert Kh.shape == (T, m, n) and kh.shape == (T, m) and Sig.shape == (T, m, m)
    np.testing.assert_allclose(Kh, K, atol=1e-4)
    np.testing.assert_allclose(kh, k, atol=1e-4)
    np.testing.assert_allclose(Sig, np.broadcast_to(np.diag(pol_var), (T, m, m)), atol=1e-5)
    # with few samples (S = 3 < n + 1), a policy prior over earlier states recovers a global
    # (time-invariant) policy; without it the fit is under-determined
    K0, k0 = K[0], k[0]
    prior = GMMPrior(max_clusters=2, min_samples_per_cluster=40, seed=0)
    X_old = rng.normal(size=(20, T, n)) * 2
    prior.update(policy_tuples(X_old, X_old @ K0.T + k0), 20)
    U0 = X @ K0.T + k0
    Kp, kp, Sp = fit_policy_linearization(X[:3], U0[:3], pol_var, prior=prior)
    Kn, _, _ = fit_policy_linearization(X[:3], U0[:3], pol_var)
    err_p, err_n = np.abs(Kp - K0).max(), np.abs(Kn - K0).max()
    assert err_p < 1e-3 < 0.1 < err_n, (err_p, err_n)
    assert np.linalg.eigvalsh(Sp).min() >= pol_var.min() - 1e-12


# -- bad input ----------------------------------------------------------------------------------
def test_bad_inputs_raise_value_errors_naming_the_argument():
    rng = np.random.default_rng(8)
    X, U = rng.normal(size=(5, 4, 2)), rng.normal(size=(5, 3, 1))
    with pytest.raises(ValueError, match=r"X must have shape \(S, T\+1, n\)"):
        fit_dynamics(X[:, :3], U)
    with pytest.raises(ValueError, match="X must have shape"):
        fit_dynamics(X[:4], U)
    bad = X.copy()
    bad[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match=r"X has non-finite entries .* samples \[2\]"):
        fit_dynamics(bad, U)
    badu = U.copy()
    badu[4, 0, 0] = np.inf
    with pytest.raises(ValueError, match=r"U has non-finite entries .* samples \[4\]"):
        fit_dynamics(X, badu)
    with pytest.raises(ValueError, match="at least 2"):
        fit_dynamics(X[:1], U[:1])
    with pytest.raises(ValueError, match="reg = 0 at least 4"):
        fit_dynamics(X[:3], U[:3], reg=0.0)
    with pytest.raises(ValueError, match="reg must be"):
        fit_dynamics(X, U, reg=-1.0)
    with pytest.raises(ValueError, match="Z and Y must have the same number of rows"):
        fit_linear_gaussian(rng.normal(size=(6, 2)), rng.normal(size=(5, 1)))
    with pytest.raises(ValueError, match=r"weights must have shape \(6\)"):
        fit_linear_gaussian(rng.normal(size=(6, 2)), rng.normal(size=(6, 1)), weights=np.ones(5))
    with pytest.raises(ValueError, match="prior Phi must have shape"):
        fit_linear_gaussian(rng.normal(size=(6, 2)), rng.normal(size=(6, 1)),
                            prior=(np.zeros(3), np.eye(2), 1.0, 1.0))
    with pytest.raises(ValueError, match="pol_var must have shape"):
        fit_policy_linearization(X[:, :3], U, np.ones(2))
    with pytest.raises(ValueError, match="pol_var must be >= 0"):
        fit_policy_linearization(X[:, :3], U, -np.ones(1))
    with pytest.raises(ValueError, match="U_pol has non-finite"):
        fit_policy_linearization(X[:, :3], badu, np.ones(1))
    with pytest.raises(ValueError, match="anchor must have shape"):
        unwrap(X, np.subtract, anchor=np.zeros(3))
    with pytest.raises(ValueError, match="x must have shape"):
        unwrap(np.zeros(4), np.subtract)
    with pytest.raises(ValueError, match="dyn_cov must be positive definite .* t = \\[1\\]"):
        cov = np.stack([np.eye(2), -np.eye(2)])
        LinearGaussianDynamics(np.zeros((2, 2, 2)), np.zeros((2, 2, 1)), np.zeros((2, 2)), cov)

    prior = GMMPrior(seed=0)
    with pytest.raises(RuntimeError, match="before any update"):
        prior.eval(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="points must hold n_trajectories = 4"):
        prior.update(np.zeros((10, 5)), 4)
    pts = rng.normal(size=(12, 5))
    pts[7, 1] = np.nan
    with pytest.raises(ValueError, match=r"points has non-finite rows .* rows \[7\]"):
        prior.update(pts, 4)
    prior.update(transition_tuples(X, U), 5)
    with pytest.raises(ValueError, match="points must have d = 5"):
        prior.update(np.zeros((6, 4)), 2)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 5\)"):
        prior.eval(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="prior must be over"):
        fit_dynamics(X[:, :, :1], U, prior=prior)
    for kw, name in (({"max_clusters": 0}, "max_clusters"), ({"strength": 0.0}, "strength"),
                     ({"max_samples": 1.5}, "max_samples"), ({"seed": -1}, "seed")):
        with pytest.raises(ValueError, match=name):
            GMMPrior(**kw)
