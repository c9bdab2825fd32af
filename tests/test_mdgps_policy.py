"""The MDGPS global policy and its S-step (gpslab.algos.mdgps.policy).

References are independent of the code under test: closed-form weighted ridge regression in
numpy, pointwise precision-weighted averages, central finite differences, numpy's mean of the
precisions.
"""

import json

import numpy as np
import pytest
import torch

from gpslab.algos.mdgps.policy import GaussianMLPPolicy, policy_variance
from gpslab.serialization import load_arrays, save_arrays


def _eye(N, m):
    return np.broadcast_to(np.eye(m), (N, m, m)).copy()


def _random_precisions(rng, N, m):
    L = rng.normal(size=(N, m, m))
    return L @ np.swapaxes(L, 1, 2) + 0.1 * np.eye(m)


def _small_problem(seed=0, N=80, d=4, m=3):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(N, d)) * np.linspace(0.5, 3.0, d) + np.arange(d)
    u = np.tanh(obs @ rng.normal(size=(d, m)))
    return obs, u, _random_precisions(rng, N, m)


# -- the fit -------------------------------------------------------------------------------------
@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_network_matches_linear_targets_on_held_out_observations(activation):
    rng = np.random.default_rng(1)
    d, m, N = 3, 2, 400
    A, b = rng.normal(size=(m, d)), rng.normal(size=m)
    obs = rng.uniform(-1, 1, size=(N, d))
    pi = GaussianMLPPolicy(d, m, hidden=(64, 64), activation=activation, seed=0)
    info = pi.fit(obs, obs @ A.T + b, _eye(N, m), weight_decay=1e-4, seed=0)
    held_out = rng.uniform(-0.9, 0.9, size=(300, d))
    err = pi.act(held_out) - (held_out @ A.T + b)
    scale = np.std(obs @ A.T + b)
    assert np.sqrt(np.mean(err**2)) < 0.02 * scale
    assert np.max(np.abs(err)) < 0.1 * scale
    assert info["loss"] < 1e-3 * info["loss_initial"]
    assert info["iterations"] == 2000 and info["history_iterations"][-1] == 2000
    assert info["loss_history"][-1] == info["loss"]


def test_held_out_early_stop_ends_at_the_plateau_with_the_fixed_fits_quality():
    """With ``holdout`` the fit stops once the held-out loss stalls, well before the cap on
    an easy problem, keeps the best check's weights and fits about as well as the full run;
    a noisy target (nothing more to learn after a while) stops it sooner than a clean one."""
    rng = np.random.default_rng(3)
    d, m, N = 3, 2, 1500
    A = rng.normal(size=(m, d))
    obs = rng.uniform(-1, 1, size=(N, d))
    clean = np.tanh(obs @ A.T)
    noisy = clean + 0.5 * rng.normal(size=clean.shape)
    test = rng.uniform(-0.9, 0.9, size=(400, d))
    errs, steps = {}, {}
    for name, u in (("clean", clean), ("noisy", noisy)):
        for holdout in (0.0, 0.2):
            pi = GaussianMLPPolicy(d, m, hidden=(32, 32), seed=0)
            info = pi.fit(obs, u, _eye(N, m), iterations=4000, batch_size=50, lr=3e-3,
                          weight_decay=1e-5, seed=1, holdout=holdout, patience=3)
            errs[name, holdout] = np.sqrt(np.mean((pi.act(test) - np.tanh(test @ A.T))**2))
            steps[name, holdout] = info.get("steps", info["iterations"])
            assert info["loss_history"][-1] == info["loss"]
            assert info["history_iterations"][-1] == steps[name, holdout]
    assert steps["noisy", 0.2] < steps["clean", 0.2] <= 4000
    assert steps["noisy", 0.2] < 0.5 * 4000
    for name in ("clean", "noisy"):
        assert errs[name, 0.2] < 1.5 * errs[name, 0.0] + 0.01, errs


def _conflicting_targets(N=300):
    rng = np.random.default_rng(2)
    obs = rng.uniform(-1, 1, size=(N, 2))
    f_a = np.stack([obs[:, 0] + 1.0, -obs[:, 1]], axis=1)
    f_b = np.stack([obs[:, 0] - 1.0, 2.0 * obs[:, 1] + 1.0], axis=1)
    return obs, f_a, f_b


def _funcs(o):
    return (np.stack([o[:, 0] + 1.0, -o[:, 1]], axis=1),
            np.stack([o[:, 0] - 1.0, 2.0 * o[:, 1] + 1.0], axis=1))


def test_precision_weighting_follows_the_confident_targets():
    obs, f_a, f_b = _conflicting_targets()
    N = obs.shape[0]
    both_obs, both_u = np.vstack([obs, obs]), np.vstack([f_a, f_b])
    # set A is sure of action 0, set B of action 1
    prec = np.concatenate([np.broadcast_to(np.diag([100.0, 1.0]), (N, 2, 2)),
                           np.broadcast_to(np.diag([1.0, 100.0]), (N, 2, 2))])
    held_out = np.random.default_rng(3).uniform(-0.8, 0.8, size=(200, 2))
    g_a, g_b = _funcs(held_out)

    weighted = GaussianMLPPolicy(2, 2, hidden=(32, 32), seed=0)
    weighted.fit(both_obs, both_u, prec, weight_decay=1e-4, seed=0)
    plain = GaussianMLPPolicy(2, 2, hidden=(32, 32), seed=0)
    plain.fit(both_obs, both_u, _eye(2 * N, 2), weight_decay=1e-4, seed=0)

    mu_w, mu_p = weighted.act(held_out), plain.act(held_out)
    optimum = np.stack([(100 * g_a[:, 0] + g_b[:, 0]) / 101, (g_a[:, 1] + 100 * g_b[:, 1]) / 101], 1)
    assert np.max(np.abs(mu_w - optimum)) < 0.1
    # the gap between the two target sets is 2 on action 0 and |3 o_1 + 1| on action 1
    assert np.max(np.abs(mu_w[:, 0] - g_a[:, 0])) < 0.1
    assert np.max(np.abs(mu_w[:, 1] - g_b[:, 1])) < 0.1
    # without the precisions the fit sits in the middle, far from either set
    assert np.max(np.abs(mu_p - 0.5 * (g_a + g_b))) < 0.1
    assert np.min(np.abs(mu_p[:, 0] - g_a[:, 0])) > 0.8
    # the precision picks per dimension: the two fits differ by about 1 on action 0
    assert np.mean(np.abs(mu_w[:, 0] - mu_p[:, 0])) > 0.8


def test_sample_weights_follow_the_heavy_samples():
    obs, f_a, f_b = _conflicting_targets(200)
    N = obs.shape[0]
    pi = GaussianMLPPolicy(2, 2, hidden=(32,), seed=0)
    w = np.concatenate([np.full(N, 100.0), np.ones(N)])
    pi.fit(np.vstack([obs, obs]), np.vstack([f_a, f_b]), _eye(2 * N, 2), weights=w,
           weight_decay=1e-4, seed=0)
    g_a, g_b = _funcs(obs)
    assert np.max(np.abs(pi.act(obs) - (100 * g_a + g_b) / 101)) < 0.1


def _weighted_ridge(obs, u, P, w, lam):
    """Closed-form minimiser of (1/N) sum w_n (W z_n + b - u_n)' P_n (...) + lam/2 ||W||^2 over
    (W, b) with z the population-standardised observations (numpy, normal equations)."""
    N, d = obs.shape
    m = u.shape[1]
    z = (obs - obs.mean(0)) / obs.std(0)
    Phi = np.zeros((N, m, m * d + m))  # mu_n = Phi_n theta, theta = [W row-major, b]
    for j in range(m):
        Phi[:, j, j * d:(j + 1) * d] = z
        Phi[:, j, m * d + j] = 1.0
    H = np.einsum("n,nki,nkl,nlj->ij", w, Phi, P, Phi) / N
    g = np.einsum("n,nki,nkl,nl->i", w, Phi, P, u) / N
    theta = np.linalg.solve(H + 0.5 * lam * np.diag([1.0] * (m * d) + [0.0] * m), g)
    W, b = theta[:m * d].reshape(m, d), theta[m * d:]
    loss = np.mean(w * np.einsum("ni,nij,nj->n", z @ W.T + b - u, P, z @ W.T + b - u))
    return W, b, loss


def test_linear_fit_converges_to_closed_form_weighted_ridge():
    rng = np.random.default_rng(4)
    N, d, m, lam = 60, 3, 2, 0.05
    obs = rng.normal(size=(N, d)) * [1.0, 3.0, 0.5] + [0.0, 1.0, -2.0]
    u = rng.normal(size=(N, m))
    P = _random_precisions(rng, N, m)  # full, correlated precisions
    w = rng.uniform(0.2, 2.0, size=N)
    W, b, loss = _weighted_ridge(obs, u, P, w, lam)

    full = GaussianMLPPolicy(d, m, hidden=(), seed=0)
    info = full.fit(obs, u, P, weights=w, iterations=3000, batch_size=N, lr=1e-2,
                    weight_decay=lam, seed=0)
    a = full.to_arrays()
    np.testing.assert_allclose(a["policy.layers.0.weight"], W, atol=1e-8)
    np.testing.assert_allclose(a["policy.layers.0.bias"], b, atol=1e-8)
    assert info["loss"] == pytest.approx(loss, rel=1e-10)
    # the linear map in raw observation units
    probe = rng.normal(size=(5, d))
    np.testing.assert_allclose(full.act(probe), ((probe - obs.mean(0)) / obs.std(0)) @ W.T + b,
                               atol=1e-8)

    # the default minibatch settings land near the same minimiser
    mini = GaussianMLPPolicy(d, m, hidden=(), seed=0)
    info = mini.fit(obs, u, P, weights=w, weight_decay=lam, seed=0)
    assert np.max(np.abs(mini.to_arrays()["policy.layers.0.weight"] - W)) < 0.05
    assert info["loss"] == pytest.approx(loss, rel=2e-3)


# -- variance, randomness ------------------------------------------------------------------------
def test_variance_is_inverse_mean_precision_diagonal():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], seed=0)
    np.testing.assert_array_equal(pi.var, np.ones(u.shape[1]))
    pi.fit(obs, u, P, iterations=5, seed=0)
    np.testing.assert_array_equal(pi.var, 1.0 / np.diagonal(P.mean(axis=0)))
    w = np.random.default_rng(5).uniform(0, 3, size=len(obs))
    pi.fit(obs, u, P, iterations=0, weights=w)
    np.testing.assert_allclose(pi.var, 1.0 / np.diagonal(np.tensordot(w, P, 1) / w.sum()),
                               rtol=1e-14)
    np.testing.assert_array_equal(policy_variance(P), 1.0 / np.diagonal(P.mean(axis=0)))


def test_fit_is_deterministic_and_leaves_global_rng_alone():
    obs, u, P = _small_problem()
    # the legacy global numpy state is what must stay untouched
    torch_state, np_state = torch.random.get_rng_state(), np.random.get_state()  # noqa: NPY002

    def fitted(init_seed, fit_seed):
        pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(16, 16), seed=init_seed)
        info = pi.fit(obs, u, P, iterations=100, batch_size=10, seed=fit_seed)
        return pi.to_arrays(), info["loss_history"]

    a1, h1 = fitted(3, 4)
    a2, h2 = fitted(3, 4)
    assert h1 == h2
    for k in a1:
        np.testing.assert_array_equal(a1[k], a2[k], err_msg=k)
    # a fit without a seed draws it from the constructor's seed: reproducible too
    b1, _ = fitted(3, None)
    b2, _ = fitted(3, None)
    np.testing.assert_array_equal(b1["policy.layers.0.weight"], b2["policy.layers.0.weight"])
    # other seeds: other initial weights, other minibatch order
    c, _ = fitted(5, 4)
    d, hd = fitted(3, 6)
    assert not np.allclose(c["policy.layers.0.weight"], a1["policy.layers.0.weight"])
    assert not np.allclose(d["policy.layers.0.weight"], a1["policy.layers.0.weight"])
    assert hd[0] == h1[0] and hd[-1] != h1[-1]  # same start, different path
    assert torch.equal(torch.random.get_rng_state(), torch_state)
    np_after = np.random.get_state()  # noqa: NPY002
    assert np_after[0] == np_state[0] and np.array_equal(np_after[1], np_state[1])


def test_calls_restore_torch_thread_count_and_threads_do_not_change_results(monkeypatch):
    obs, u, P = _small_problem()
    before = torch.get_num_threads()
    seen = []  # recorded, not applied
    monkeypatch.setattr(torch, "set_num_threads", seen.append)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 7)  # as if torch used 7 threads
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(8,), seed=0)
    pi.fit(obs, u, P, iterations=10, seed=0)
    pi.act(obs)
    pi.jacobian(obs[:2])
    assert seen == [1, 7] * 3  # each call ran on 1 thread and put 7 back
    seen.clear()
    pi.threads = None
    pi.act(obs)
    assert seen == []  # None: torch's setting untouched
    monkeypatch.undo()
    other = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(8,), seed=0, threads=2)
    other.fit(obs, u, P, iterations=10, seed=0)  # really on 2 threads
    assert torch.get_num_threads() == before
    np.testing.assert_allclose(other.act(obs), pi.act(obs), rtol=1e-12)
    with pytest.raises(ValueError, match="threads"):
        GaussianMLPPolicy(4, 3, threads=0)


def test_normalisation_kept_and_renormalisation_preserves_the_function():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(16,), activation="tanh", seed=0)
    pi.fit(obs, u, P, iterations=50, seed=0)
    np.testing.assert_allclose(pi.obs_mean, obs.mean(0), rtol=1e-14)
    np.testing.assert_allclose(pi.obs_std, obs.std(0), rtol=1e-14)
    other = 3.0 * obs[::-1] - 5.0
    probe = np.random.default_rng(6).normal(size=(7, obs.shape[1]))
    before = pi.act(probe)
    pi.fit(other, u, P, iterations=0)  # kept: no renormalisation by default
    np.testing.assert_allclose(pi.obs_mean, obs.mean(0), rtol=1e-14)
    np.testing.assert_array_equal(pi.act(probe), before)
    pi.fit(other, u, P, iterations=0, renormalize=True)
    np.testing.assert_allclose(pi.obs_mean, other.mean(0), rtol=1e-14)
    np.testing.assert_allclose(pi.act(probe), before, rtol=1e-12, atol=1e-12)


def test_constant_observation_dimension_is_not_amplified():
    obs, u, P = _small_problem()
    obs[:, 1] = 7.0
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], seed=0)
    pi.fit(obs, u, P, iterations=20, seed=0)
    assert pi.obs_std[1] == 1.0 and pi.obs_mean[1] == 7.0
    assert np.all(np.isfinite(pi.act(obs + 1.0)))


# -- acting ----------------------------------------------------------------------------------------
def test_act_shapes_dtype_and_clipping():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], 3, seed=0, action_low=[-0.05, -np.inf, -1.0],
                           action_high=0.05)
    pi.fit(obs, 10 * u, P, iterations=200, seed=0)
    a = pi.act(obs)
    assert a.shape == (len(obs), 3) and a.dtype == np.float64
    assert pi.act(obs[0]).shape == (3,)
    np.testing.assert_array_equal(pi.act(obs[0]), a[0])
    assert np.all(a[:, 0] >= -0.05) and np.all(a <= 0.05)
    mu = pi.mean(obs)
    assert np.any(np.abs(mu[:, 0]) > 0.05)  # the clip did something
    np.testing.assert_array_equal(a, np.clip(mu, [-0.05, -np.inf, -1.0], 0.05))


def test_sample_is_mean_plus_scaled_standard_normal():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], seed=0)
    pi.fit(obs, u, P, iterations=10, seed=0)
    o = np.repeat(obs[:1], 20000, axis=0)
    s = pi.sample(o, np.random.default_rng(7))
    eps = np.random.default_rng(7).standard_normal(s.shape)
    np.testing.assert_allclose(s, pi.act(o) + np.sqrt(pi.var) * eps, rtol=1e-15)
    np.testing.assert_allclose(s.std(0), np.sqrt(pi.var), rtol=0.03)
    assert pi.sample(obs[0], np.random.default_rng(0)).shape == (u.shape[1],)
    with pytest.raises(TypeError, match="rng"):
        pi.sample(obs, 0)


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
def test_jacobian_equals_finite_differences(activation):
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(16, 16), activation=activation,
                           seed=1)
    pi.fit(obs, u, P, iterations=200, seed=0)
    o = obs[:6]
    J = pi.jacobian(o)
    assert J.shape == (6, u.shape[1], obs.shape[1])
    h = 1e-6
    fd = np.stack([(pi.act(o + h * e) - pi.act(o - h * e)) / (2 * h)
                   for e in np.eye(obs.shape[1])], axis=-1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(pi.jacobian(o[0]), J[0], rtol=1e-12, atol=1e-15)


def test_jacobian_of_linear_policy_is_its_weight_over_scale():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(), seed=0)
    pi.fit(obs, u, P, iterations=10, seed=0)
    W = pi.to_arrays()["policy.layers.0.weight"]
    np.testing.assert_allclose(pi.jacobian(obs[:3]), np.broadcast_to(W / obs.std(0), (3,) + W.shape),
                               rtol=1e-14)


# -- files -------------------------------------------------------------------------------------
def _fitted_policy():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(obs.shape[1], u.shape[1], hidden=(8, 5), activation="tanh", seed=0,
                           action_low=[-1.0, -np.inf, -0.5], action_high=[1.0, np.inf, 2.0])
    pi.fit(obs, u, P, iterations=30, seed=0)
    return pi, obs


def test_round_trip_through_a_file_gives_identical_actions(tmp_path):
    pi, obs = _fitted_policy()
    path = save_arrays(tmp_path / "pi", pi.to_arrays(), kind="GaussianMLPPolicy",
                       metadata={"config": pi.config()})
    arrays, meta = load_arrays(path, kind="GaussianMLPPolicy")
    back = GaussianMLPPolicy.from_arrays(meta["config"], arrays)
    assert back.config() == pi.config() == json.loads(json.dumps(pi.config()))
    np.testing.assert_array_equal(back.act(obs * 3), pi.act(obs * 3))
    np.testing.assert_array_equal(back.jacobian(obs), pi.jacobian(obs))
    np.testing.assert_array_equal(back.var, pi.var)
    np.testing.assert_array_equal(back.action_low, pi.action_low)
    assert back.normalized
    # a prefix lets several objects share a file
    other = GaussianMLPPolicy.from_arrays(pi.config(), pi.to_arrays("net."), prefix="net.")
    np.testing.assert_array_equal(other.act(obs), pi.act(obs))


def _tampered(change):
    pi, _ = _fitted_policy()
    config, arrays = pi.config(), pi.to_arrays()
    change(config, arrays)
    return config, arrays


@pytest.mark.parametrize("change, message", [
    (lambda c, a: a.update({"policy.layers.1.weight": a["policy.layers.1.weight"].T}),
     r"'policy\.layers\.1\.weight' has shape"),
    (lambda c, a: a.update({"policy.obs_std": a["policy.obs_std"].astype(np.float32)}),
     r"'policy\.obs_std' has dtype float32"),
    (lambda c, a: a.update({"policy.var": a["policy.var"][:2]}), r"'policy\.var' has shape"),
    (lambda c, a: a.pop("policy.layers.2.bias"), r"missing tensor 'policy\.layers\.2\.bias'"),
    (lambda c, a: a.update({"policy.layers.3.weight": np.zeros((1, 1))}),
     r"policy\.layers\.3\.weight"),
    (lambda c, a: a["policy.layers.0.bias"].__setitem__(0, np.nan),
     r"'policy\.layers\.0\.bias' contains non-finite"),
    (lambda c, a: a["policy.var"].__setitem__(1, -1.0), r"'policy\.var' must be > 0"),
    (lambda c, a: c.update(hidden=[8, 6]), r"'policy\.layers\.1\.weight' has shape"),
    (lambda c, a: c.update(activation="sin"), r"activation"),
    (lambda c, a: c.update(dtype="float32"), r"dtype"),
    (lambda c, a: c.update(act_dim=0), r"act_dim"),
    (lambda c, a: c.update(action_low=[0.0]), r"action_low"),
    (lambda c, a: c.update(surprise=1), r"unknown keys \['surprise'\]"),
    (lambda c, a: c.pop("hidden"), r"lacks \['hidden'\]"),
])
def test_tampered_arrays_or_config_do_not_load(change, message):
    config, arrays = _tampered(change)
    with pytest.raises(ValueError, match=message):
        GaussianMLPPolicy.from_arrays(config, arrays)


def test_tensors_of_other_objects_in_the_file_are_ignored():
    pi, obs = _fitted_policy()
    arrays = {**pi.to_arrays(), "controller.K": np.zeros((3, 2, 2), dtype=np.float32)}
    np.testing.assert_array_equal(GaussianMLPPolicy.from_arrays(pi.config(), arrays).act(obs),
                                  pi.act(obs))


# -- bad input -----------------------------------------------------------------------------------
def _bad(name):
    obs, u, P = _small_problem()
    kw = {}
    if name == "obs_rows":
        u = u[:-1]
    elif name == "obs_cols":
        obs = obs[:, :-1]
    elif name == "obs_nan":
        obs[3, 1] = np.nan
    elif name == "u_nan":
        u[0, 0] = np.inf
    elif name == "prec_neg":
        P[5] = -np.eye(3)
    elif name == "prec_asym":
        P[5, 0, 1] += 1.0
    elif name == "prec_shape":
        P = P[:, :2, :2]
    elif name == "prec_zero":
        P[:, 2, :] = 0.0
        P[:, :, 2] = 0.0
    else:
        kw = {"weights_neg": {"weights": -np.ones(len(obs))},
              "weights_shape": {"weights": np.ones(3)},
              "lr_zero": {"lr": 0.0}, "lr_neg": {"lr": -1e-3}, "batch_zero": {"batch_size": 0},
              "batch_float": {"batch_size": 2.5}, "iter_neg": {"iterations": -1},
              "wd_neg": {"weight_decay": -1.0}, "threads_zero": {"threads": 0},
              "seed_neg": {"seed": -2}, "renorm": {"renormalize": "yes"},
              "holdout_big": {"holdout": 0.5}, "holdout_neg": {"holdout": -0.1},
              "holdout_str": {"holdout": "0.1"},
              "patience_zero": {"holdout": 0.1, "patience": 0}}[name]
    return obs, u, P, kw


@pytest.mark.parametrize("case, argument", [
    ("obs_rows", "u_target"), ("obs_cols", "obs"), ("obs_nan", "obs"), ("u_nan", "u_target"),
    ("prec_neg", "precision"), ("prec_asym", "precision"), ("prec_shape", "precision"),
    ("prec_zero", "precision"), ("weights_neg", "weights"), ("weights_shape", "weights"),
    ("lr_zero", "lr"), ("lr_neg", "lr"), ("batch_zero", "batch_size"),
    ("batch_float", "batch_size"), ("iter_neg", "iterations"), ("wd_neg", "weight_decay"),
    ("threads_zero", "threads"), ("seed_neg", "seed"), ("renorm", "renormalize"),
    ("holdout_big", "holdout"), ("holdout_neg", "holdout"), ("holdout_str", "holdout"),
    ("patience_zero", "patience"),
])
def test_bad_fit_arguments_raise_naming_the_argument(case, argument):
    obs, u, P, kw = _bad(case)
    pi = GaussianMLPPolicy(4, 3, hidden=(8,), seed=0)
    before = pi.to_arrays()
    with pytest.raises(ValueError, match=argument):
        pi.fit(obs, u, P, **{"iterations": 5, **kw})
    after = pi.to_arrays()  # a refused fit changes nothing
    assert not pi.normalized and all(np.array_equal(before[k], after[k]) for k in before)


def test_diverged_fit_raises_and_leaves_the_policy_unchanged():
    obs, u, P = _small_problem()
    pi = GaussianMLPPolicy(4, 3, hidden=(), seed=0)
    before = pi.to_arrays()
    with pytest.raises(FloatingPointError, match="lr"):
        pi.fit(obs, u, P, iterations=100, lr=1e200)
    after = pi.to_arrays()
    assert not pi.normalized and all(np.array_equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("kwargs, argument", [
    ({"activation": "sin"}, "activation"), ({"hidden": (8, 0)}, r"hidden\[1\]"),
    ({"hidden": 64}, "hidden"), ({"obs_dim": 0}, "obs_dim"), ({"act_dim": 1.5}, "act_dim"),
    ({"action_low": [0.0, 0.0]}, "action_low"), ({"action_high": [np.nan] * 3}, "action_high"),
    ({"action_low": 1.0, "action_high": 0.0}, "action_low"), ({"seed": -1}, "seed"),
])
def test_bad_constructor_arguments_raise_naming_the_argument(kwargs, argument):
    args = {"obs_dim": 4, "act_dim": 3, **kwargs}
    with pytest.raises(ValueError, match=argument):
        GaussianMLPPolicy(args.pop("obs_dim"), args.pop("act_dim"), **args)


@pytest.mark.parametrize("method", ["act", "mean", "jacobian"])
def test_bad_observations_raise_naming_obs(method):
    pi = GaussianMLPPolicy(4, 3, seed=0)
    for bad in (np.zeros(3), np.zeros((2, 5)), np.zeros((2, 2, 4)), np.full(4, np.nan)):
        with pytest.raises(ValueError, match="obs"):
            getattr(pi, method)(bad)


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu"])
def test_inference_is_act_without_torch_and_follows_fits_and_loads(activation):
    """``inference`` (predict's path: numpy views of the weights) equals ``act`` to rounding,
    before and after a fit changes the weights in place and after a load; an activation numpy
    lacks here (elu) runs through torch."""
    rng = np.random.default_rng(3)
    pi = GaussianMLPPolicy(3, 2, hidden=(16, 8), activation=activation, seed=0,
                           action_low=[-1.0, -2.0], action_high=[1.0, 2.0])
    o = rng.standard_normal((40, 3)) * 2
    np.testing.assert_allclose(pi.inference(o), pi.act(o), rtol=0, atol=1e-12)
    before = pi.inference(o[0])
    pi.fit(o, np.tanh(o[:, :2]), np.broadcast_to(np.eye(2), (40, 2, 2)), iterations=50,
           batch_size=10, lr=1e-2, seed=1)
    assert not np.allclose(pi.inference(o[0]), before)  # the fit shows through
    np.testing.assert_allclose(pi.inference(o), pi.act(o), rtol=0, atol=1e-12)
    back = GaussianMLPPolicy.from_arrays(pi.config(), pi.to_arrays("p."), "p.")
    np.testing.assert_allclose(back.inference(o), pi.act(o), rtol=0, atol=1e-12)
    assert pi.inference(o[0]).shape == (2,)
    with pytest.raises(ValueError, match="obs must have shape"):
        pi.inference(np.zeros(4))
