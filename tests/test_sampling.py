"""The one sampler (gpslab.sampling): batched closed-loop rollouts, their compiled fast path,
noise, non-finite rows, transition counts and open-loop replays.

References: a hand-written closed loop over ``step_state`` (one row, one step at a time), the
numpy ``step_state`` path for the compiled one, ``numpy.random.default_rng(seed)`` for the
documented noise order, Monte Carlo statistics with tolerances from the standard error, a
transition count taken by wrapping the raw simulator's ``step_state`` in the test, and toy
simulators defined here (a linear one with m = 3, one that returns NaN past a threshold, with
a numpy and a compiled one-step transition).
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from conftest import count_rows  # tests/ is on sys.path
from numba import cfunc, types

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.costs import Cost
from gpslab.lq import LinearGaussianController
from gpslab.sampling import NativeRollouts, open_loop, sample
from gpslab.simulator import NativeStep, counted

ENV_ID = "gpslab/Pendulum-track-state-v0"
TAU = 5.0  # the pendulum's torque limit in these tests


def pendulum(integrator="semi_implicit", **kw):
    kw = dict(cost="final_only", horizon=137, max_torque=TAU, integrator=integrator) | kw
    return gymnasium.make(ENV_ID, **kw).unwrapped


def wrapped(d):
    d = np.array(d, dtype=float)
    d[..., 0] = (d[..., 0] + np.pi) % (2 * np.pi) - np.pi
    return d


def random_controller(rng, T, n=2, m=1, *, cov=False, u_scale=3.0):
    """A controller with real feedback (K pulls the angle), references near the swing-up."""
    x_ref = np.column_stack([np.linspace(np.pi / 2, np.pi, T + 1), rng.normal(0, 0.5, T + 1)])
    K = -np.abs(rng.normal(8.0, 2.0, (T, m, n))) * np.array([1.0, 0.3])[:n]
    k = rng.normal(0, 1.0, (T, m))
    u_ref = rng.uniform(-u_scale, u_scale, (T, m))
    C = None
    if cov:
        L = rng.normal(size=(T, m, m)) * 0.7
        C = L @ np.swapaxes(L, 1, 2) + 0.2 * np.eye(m)
    return LinearGaussianController(K, k, x_ref, u_ref, C)


def hand_closed_loop(sim, ctrl, x0, T, alpha=1.0, eps=None):
    """One row, one step at a time: u = clip(u_ref + alpha k + K (x (-) x_ref) + chol eps)."""
    x = np.array(x0, dtype=float)
    xs, us = [x], []
    for t in range(T):
        dx = sim.state_difference(x, ctrl.x_ref[t])
        u = ctrl.u_ref[t] + alpha * ctrl.k[t] + ctrl.K[t] @ dx
        if eps is not None and ctrl.chol is not None:
            u = u + ctrl.chol[t] @ eps[t]
        u = np.clip(u, sim.action_low, sim.action_high)
        x = np.asarray(sim.step_state(x[None], u[None]), dtype=float)[0]
        xs.append(x)
        us.append(u)
    return np.array(xs), np.array(us)


def assert_same_rollouts(a, b, tol=1e-12):
    assert a.x.shape == b.x.shape and a.u.shape == b.u.shape
    np.testing.assert_allclose(wrapped(a.x - b.x), 0.0, atol=tol)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=tol)
    np.testing.assert_array_equal(a.finite, b.finite)
    if a.cost is not None or b.cost is not None:
        np.testing.assert_allclose(a.cost, b.cost, rtol=tol, atol=tol)


# -------------------------------------------------------------------------- toy simulators ----


class QuadraticCost(Cost):
    """sum_t (|x_t|^2 + |u_t|^2) + 10 |x_T|^2 (no derivatives needed here)."""

    def __init__(self, n, m):
        self.state_dim, self.action_dim = n, m

    def running(self, x, u, t):
        return np.sum(np.atleast_2d(x) ** 2, axis=1) + np.sum(np.atleast_2d(u) ** 2, axis=1)

    def terminal(self, x):
        return 10.0 * np.sum(np.atleast_2d(x) ** 2, axis=1)


class ToyLinear:
    """x' = A x + B clip(u) with n = 2, m = 3; no native step (the numpy path only)."""

    def __init__(self, limit=np.inf):
        self.state_dim, self.action_dim, self.dt = 2, 3, 0.1
        self.A = np.array([[1.0, 0.1], [0.0, 0.95]])
        self.B = np.array([[0.0, 0.1, -0.05], [0.1, 0.0, 0.2]])
        self.action_low, self.action_high = np.full(3, -limit), np.full(3, limit)
        self.cost = QuadraticCost(2, 3)

    def get_state(self):
        return np.zeros(2)

    def set_state(self, x):
        pass

    def step_state(self, x, u):
        u = np.clip(np.atleast_2d(u), self.action_low, self.action_high)
        return np.atleast_2d(x) @ self.A.T + u @ self.B.T

    def state_difference(self, a, b):
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


_sig = types.void(types.CPointer(types.double), types.CPointer(types.double),
                  types.CPointer(types.double), types.CPointer(types.double))


@cfunc(_sig)
def _blowup_step(x, u, p, out):
    y = x[0] + u[0]
    out[0] = np.nan if y > p[0] else y


class BlowUp:
    """x' = x + u (n = m = 1), NaN once x' exceeds ``threshold``; optional compiled step."""

    def __init__(self, threshold=3.5, native=False):
        self.state_dim, self.action_dim, self.dt = 1, 1, 1.0
        self.action_low, self.action_high = np.array([-10.0]), np.array([10.0])
        self.threshold = threshold
        self.cost = QuadraticCost(1, 1)
        if native:
            self.native_step = lambda: NativeStep(_blowup_step.ctypes, None,
                                                  np.array([threshold]))

    def get_state(self):
        return np.zeros(1)

    def set_state(self, x):
        pass

    def step_state(self, x, u):
        y = np.atleast_2d(x) + np.clip(np.atleast_2d(u), self.action_low, self.action_high)
        return np.where(y > self.threshold, np.nan, y)

    def state_difference(self, a, b):
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


# ------------------------------------------------------- native path == step_state path ----


def _cases(rng, T):
    c1 = random_controller(rng, T)
    cs = [random_controller(rng, T) for _ in range(3)]
    noisy = [random_controller(rng, T, cov=True), random_controller(rng, T),
             random_controller(rng, T, cov=True)]  # the middle one is deterministic
    x0s = np.column_stack([rng.uniform(0, 2 * np.pi, 3) - np.pi, rng.normal(0, 1, 3)])
    return {
        "one controller": (c1, dict(x0=x0s[0])),
        "one controller, 3 conditions": (c1, dict(x0=x0s)),
        "3 controllers": (cs, dict(x0=x0s)),
        "3 controllers, shared x0": (cs, dict(x0=x0s[1])),
        "alphas": (c1, dict(x0=x0s[0], alphas=np.array([1.0, 0.5, 0.25, 0.0]))),
        "noise": (noisy[0], dict(x0=x0s[0], noise=True, seed=3, n_samples=5)),
        "noise, 3 controllers": (noisy, dict(x0=x0s, noise=True, seed=4, n_samples=4)),
        "noise, step costs": (noisy, dict(x0=x0s, noise=True, seed=4, n_samples=2,
                                          step_costs=True)),
        "no cost": (cs, dict(x0=x0s, cost=False)),
    }


CASE_NAMES = list(_cases(np.random.default_rng(0), 3))


@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
@pytest.mark.parametrize("case", CASE_NAMES)
def test_native_path_equals_step_state_path(integrator, case):
    T = 40
    policy, kw = _cases(np.random.default_rng(1), T)[case]
    sim = count_rows(pendulum(integrator))
    fast = sample(sim, policy, **kw)
    native_rows = sim.rows_evaluated
    slow = sample(sim, policy, native=False, **kw)
    assert native_rows == 0  # the compiled path ran (no step_state call)
    assert sim.rows_evaluated - native_rows == slow.transitions
    assert_same_rollouts(fast, slow)
    assert fast.transitions == slow.transitions == int(np.prod(slow.shape))
    if kw.get("noise"):
        np.testing.assert_array_equal(fast.eps, slow.eps)
    if kw.get("step_costs"):
        np.testing.assert_allclose(fast.step_cost, slow.step_cost, rtol=1e-12)
    # the clipping was exercised: some controls sit on the limits
    assert np.any(np.abs(slow.u) == TAU) and np.any(np.abs(slow.u) < TAU)


@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_prepared_native_rollouts_equal_the_general_path(integrator):
    rng = np.random.default_rng(2)
    sim = counted(pendulum(integrator))
    ctrl = random_controller(rng, 30)
    x0, alphas = np.array([0.3, -0.2]), np.array([1.0, 0.3, 0.0])
    prepared = NativeRollouts(sim)
    fast = sample(sim, ctrl, x0, alphas=alphas, native=prepared)
    assert sim.num_transitions == 3 * 30
    slow = sample(sim, ctrl, x0, alphas=alphas, native=False)
    assert_same_rollouts(fast, slow)
    # the line-search shortcut (gpslab._fastpath) and the general compiled path agree exactly,
    # also for a stochastic controller sampled without noise (its means)
    general = sample(sim, ctrl, x0[None], alphas=alphas, native=prepared)
    np.testing.assert_array_equal(fast.x, general.x)
    np.testing.assert_array_equal(fast.cost, general.cost)
    noisy = random_controller(rng, 30, cov=True)
    np.testing.assert_array_equal(sample(sim, noisy, x0, alphas=alphas, native=prepared).x,
                                  sample(sim, noisy.deterministic(), x0[None], alphas=alphas,
                                         native=prepared).x)


# ------------------------------------------------- controls, replay, hand-written loop ----


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_rollouts_equal_a_hand_written_closed_loop(native, integrator):
    """States, clipped controls and costs against one-row-at-a-time loops over step_state,
    with alphas and with noise (eps from default_rng(seed) in (C, S, T, m) order)."""
    rng = np.random.default_rng(5)
    T = 50
    sim = pendulum(integrator)
    ctrl = random_controller(rng, T, cov=True, u_scale=8.0)  # u_ref beyond the limits too
    x0 = np.array([[1.0, 0.5], [-2.5, -1.0]])
    res = sample(sim, ctrl, x0, n_samples=3, noise=True, seed=11, native=native)
    eps = np.random.default_rng(11).standard_normal((2, 3, T, 1))
    np.testing.assert_array_equal(res.eps, eps)
    tol = 1e-12  # the sampler adds the noise and feedback terms in another order
    for c in range(2):
        for s in range(3):
            xs, us = hand_closed_loop(sim, ctrl, x0[c], T, eps=eps[c, s])
            np.testing.assert_allclose(wrapped(res.x[c, s] - xs), 0.0, atol=tol)
            np.testing.assert_allclose(res.u[c, s], us, rtol=0, atol=tol)
            assert res.cost[c, s] == pytest.approx(float(sim.cost.total(xs, us)), rel=1e-12)
    assert np.all(res.u <= TAU) and np.all(res.u >= -TAU)
    assert np.sum(np.abs(res.u) == TAU) > 10  # clipped controls are returned clipped
    # the states are the replay of the returned controls
    xs = res.x.reshape(-1, T + 1, 2)
    us = res.u.reshape(-1, T, 1)
    for t in range(T):
        np.testing.assert_allclose(wrapped(sim.step_state(xs[:, t], us[:, t]) - xs[:, t + 1]),
                                   0.0, atol=tol)
    # alphas scale the feed-forward term only
    res_a = sample(sim, ctrl.deterministic(), x0[0], alphas=np.array([0.7, 0.0]), native=native)
    for a, alpha in enumerate((0.7, 0.0)):
        xs, us = hand_closed_loop(sim, ctrl, x0[0], T, alpha=alpha)
        np.testing.assert_allclose(wrapped(res_a.x[a, 0] - xs), 0.0, atol=tol)
        np.testing.assert_allclose(res_a.u[a, 0], us, rtol=0, atol=tol)


def test_superball_rollout_equals_a_hand_written_closed_loop():
    """m = 12, n = 84 (state_difference wraps rotation vectors): a 3-step closed loop."""
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0")
    env.reset(seed=0)
    sim = env.unwrapped
    n, m, T = sim.state_dim, sim.action_dim, 3
    rng = np.random.default_rng(0)
    x0 = sim.get_state()
    mid = 0.5 * (sim.action_low + sim.action_high)
    ctrl = LinearGaussianController(0.05 * rng.normal(size=(T, m, n)), np.zeros((T, m)),
                                    np.repeat(x0[None], T + 1, 0),
                                    mid + rng.uniform(-0.3, 0.3, (T, m)))
    res = sample(sim, ctrl, x0)
    xs, us = hand_closed_loop(sim, ctrl, x0, T)
    np.testing.assert_allclose(res.x[0, 0], xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.u[0, 0], us, rtol=0, atol=1e-12)
    assert np.any(res.u == sim.action_low) or np.any(res.u == sim.action_high)
    assert res.cost[0, 0] == pytest.approx(float(sim.cost.total(xs, us)), rel=1e-12)


# ------------------------------------------------------------------------------- seeds ----


@pytest.mark.parametrize("native", [True, False])
def test_same_seed_reproduces_different_seed_differs(native):
    rng = np.random.default_rng(6)
    sim = pendulum(max_torque=1000.0)  # no clipping that could hide the noise
    ctrl = random_controller(rng, 30, cov=True)
    kw = dict(n_samples=4, noise=True, native=native)
    a = sample(sim, ctrl, np.zeros(2), seed=1, **kw)
    b = sample(sim, ctrl, np.zeros(2), seed=1, **kw)
    c = sample(sim, ctrl, np.zeros(2), seed=2, **kw)
    g = sample(sim, ctrl, np.zeros(2), seed=np.random.default_rng(1), **kw)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.eps, b.eps)
    np.testing.assert_array_equal(a.x, g.x)  # a Generator seeded alike gives the same draws
    assert np.all(np.abs(a.x[..., 1:, :] - c.x[..., 1:, :]).max(axis=(-1, -2)) > 1e-6)
    assert not np.allclose(a.eps, c.eps)
    # samples of one condition differ from each other
    assert np.abs(a.x[0, 0] - a.x[0, 1]).max() > 1e-6


def test_given_noise_array_is_used_as_eps():
    rng = np.random.default_rng(7)
    sim = pendulum()
    ctrl = random_controller(rng, 20, cov=True)
    eps = rng.standard_normal((1, 2, 20, 1))
    res = sample(sim, ctrl, np.zeros(2), n_samples=2, noise=eps)
    for s in range(2):
        xs, _ = hand_closed_loop(sim, ctrl, np.zeros(2), 20, eps=eps[0, s])
        np.testing.assert_allclose(wrapped(res.x[0, s] - xs), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="noise must have shape"):
        sample(sim, ctrl, np.zeros(2), n_samples=3, noise=eps)


# ---------------------------------------------------------------------- noise statistics ----


def _check_moments(d, Sigma, S, z=4.5):
    """Sample mean and covariance of d (S, m) against 0 and Sigma within z standard errors."""
    mean = d.mean(axis=0)
    se_mean = np.sqrt(np.diag(Sigma) / S)
    assert np.all(np.abs(mean) <= z * se_mean), (mean, se_mean)
    cov = np.cov(d, rowvar=False, bias=False).reshape(Sigma.shape)
    # Var of a sample covariance entry of Gaussians: (S_ii S_jj + S_ij^2) / S
    se_cov = np.sqrt((np.outer(np.diag(Sigma), np.diag(Sigma)) + Sigma**2) / S)
    assert np.all(np.abs(cov - Sigma) <= z * se_cov), (cov, Sigma, se_cov)


def test_control_noise_has_the_controller_covariance():
    """Zero gains, Sigma_t per step (m = 3, no limits): the applied controls minus the mean
    are N(0, Sigma_t) (Monte Carlo over S samples, tolerance from the standard error)."""
    rng = np.random.default_rng(8)
    T, n, m, S = 3, 2, 3, 4000
    L = rng.normal(size=(T, m, m))
    Sigma = L @ np.swapaxes(L, 1, 2) + 0.1 * np.eye(m)
    u_ref, k = rng.normal(size=(T, m)), rng.normal(size=(T, m))
    ctrl = LinearGaussianController(np.zeros((T, m, n)), k, np.zeros((T + 1, n)), u_ref, Sigma)
    res = sample(ToyLinear(), ctrl, np.array([0.5, -0.5]), n_samples=S, noise=True, seed=0)
    for t in range(T):
        _check_moments(res.u[0, :, t] - u_ref[t] - k[t], Sigma[t], S)
    # the noise is independent across time steps: cross-covariance of t = 0 and t = 1 ~ 0
    d0, d1 = res.u[0, :, 0] - u_ref[0] - k[0], res.u[0, :, 1] - u_ref[1] - k[1]
    cross = d0.T @ d1 / S
    se = np.sqrt(np.outer(np.diag(Sigma[0]), np.diag(Sigma[1])) / S)
    assert np.all(np.abs(cross) <= 4.5 * se)


def test_native_control_noise_has_the_controller_variance():
    """The same on the pendulum's compiled path (m = 1, limits far away)."""
    T, S = 2, 4000
    var = np.array([[[0.25]], [[2.0]]])
    ctrl = LinearGaussianController(np.zeros((T, 1, 2)), np.zeros((T, 1)), np.zeros((T + 1, 2)),
                                    np.full((T, 1), 0.5), var)
    sim = count_rows(pendulum(max_torque=1000.0))
    res = sample(sim, ctrl, np.zeros(2), n_samples=S, noise=True, seed=1)
    assert sim.rows_evaluated == 0  # compiled
    for t in range(T):
        _check_moments(res.u[0, :, t] - 0.5, var[t], S)


# ---------------------------------------------------------------------- callable policy ----


def test_callable_policy_gets_rows_and_time():
    sim = pendulum()
    calls = []

    def policy(x, t):
        calls.append((x.copy(), t))
        return -4.0 * np.sin(x[:, :1]) + 0.1 * t - x[:, 1:]

    x0 = np.array([[0.5, 0.0], [2.0, 1.0]])
    T, S = 12, 3
    res = sample(sim, policy, x0, n_samples=S, horizon=T, noise=True, seed=0)
    assert [t for _, t in calls] == list(range(T))
    for t, (x, _) in enumerate(calls):
        assert x.shape == (2 * S, 2)
        np.testing.assert_array_equal(x, res.x[:, :, t].reshape(-1, 2))
    # a callable adds its own noise: noise=True draws eps but the controls are the policy's
    for c in range(2):
        xs, us = [x0[c]], []
        for t in range(T):
            u = np.clip(-4.0 * np.sin(xs[-1][:1]) + 0.1 * t - xs[-1][1:], -TAU, TAU)
            xs.append(sim.step_state(xs[-1][None], u[None])[0])
            us.append(u)
        for s in range(S):
            np.testing.assert_array_equal(res.x[c, s], np.array(xs))
            np.testing.assert_array_equal(res.u[c, s], np.array(us))
    with pytest.raises(ValueError, match="horizon"):
        sample(sim, policy, x0)


# ------------------------------------------------------------------- non-finite rollouts ----


@pytest.mark.parametrize("native", [False, True])
def test_non_finite_rows_are_nan_from_there(native):
    """x' = x + 1 turns NaN past 3.5: from x0 = 0, 1, 2 the first NaN state is at t = 4, 3, 2;
    from x0 = -20 the row stays finite."""
    T = 6
    sim = count_rows(BlowUp(native=native))
    csim = counted(sim)
    ctrl = LinearGaussianController(np.zeros((T, 1, 1)), np.zeros((T, 1)), np.zeros((T + 1, 1)),
                                    np.ones((T, 1)))
    x0 = np.array([[0.0], [1.0], [2.0], [-20.0]])
    res = sample(csim, ctrl, x0, native=native)
    first_nan = [4, 3, 2, None]
    for c, tf in enumerate(first_nan):
        x, u = res.x[c, 0, :, 0], res.u[c, 0, :, 0]
        if tf is None:
            np.testing.assert_array_equal(x, -20.0 + np.arange(T + 1))
            np.testing.assert_array_equal(u, 1.0)
            assert res.finite[c, 0]
            assert res.cost[c, 0] == pytest.approx(float(np.sum(x[:T] ** 2) + T + 10 * x[T] ** 2))
            continue
        np.testing.assert_array_equal(x[:tf], x0[c, 0] + np.arange(tf))
        assert np.all(np.isnan(x[tf:]))
        # the control that produced the first NaN state and all later ones are NaN too
        np.testing.assert_array_equal(u[:tf - 1], 1.0)
        assert np.all(np.isnan(u[tf - 1:]))
        assert not res.finite[c, 0] and res.cost[c, 0] == np.inf
    if native:  # the compiled path stops a row at its first NaN state
        assert sim.rows_evaluated == 0
        assert res.transitions == csim.num_transitions == 4 + 3 + 2 + T
    else:  # the batched path keeps feeding every row a harmless point: R T rows
        assert res.transitions == csim.num_transitions == sim.rows_evaluated == 4 * T


# ------------------------------------------------------------------------ transition counts ----


def test_counted_transitions_equal_an_independent_count():
    rng = np.random.default_rng(9)
    T = 25
    raw = count_rows(pendulum("rk4"))
    sim = counted(raw)
    ctrls = [random_controller(rng, T, cov=True) for _ in range(2)]
    x0 = np.array([[0.1, 0.0], [1.0, 0.2]])
    # numpy path: the count equals the rows the raw step_state evaluated
    res = sample(sim, ctrls, x0, n_samples=3, noise=True, seed=0, native=False)
    assert raw.rows_evaluated == 2 * 3 * T
    assert sim.num_transitions == raw.rows_evaluated == res.transitions
    # a callable policy goes the numpy way too
    res = sample(sim, lambda x, t: np.zeros((x.shape[0], 1)), x0, n_samples=2, horizon=T)
    assert sim.num_transitions == raw.rows_evaluated == 6 * T + 4 * T == 6 * T + res.transitions
    # native path: R * T recorded, none through step_state
    before = sim.num_transitions
    res = sample(sim, ctrls, x0, n_samples=3, noise=True, seed=0)
    assert raw.rows_evaluated == before
    assert sim.num_transitions - before == 2 * 3 * T == res.transitions
    before = sim.num_transitions
    sample(sim, ctrls[0], x0[0], alphas=np.array([1.0, 0.5, 0.25]))
    assert sim.num_transitions - before == 3 * T
    # open loop on both paths
    before, raw_before = sim.num_transitions, raw.rows_evaluated
    open_loop(sim, x0[0], np.zeros((T, 1)), cost=True)
    assert sim.num_transitions - before == T and raw.rows_evaluated == raw_before
    open_loop(sim, x0[0], np.zeros((T, 1)), native=False)
    assert sim.num_transitions - before == 2 * T and raw.rows_evaluated == raw_before + T


# -------------------------------------------------------------------------------- open loop ----


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("cost", [True, False])
@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_open_loop_equals_a_loop_over_step_state(native, cost, integrator):
    rng = np.random.default_rng(10)
    sim = pendulum(integrator)
    T = 60
    u = rng.uniform(-2 * TAU, 2 * TAU, (T, 1))
    x0 = np.array([2.0, -0.5])
    res = open_loop(sim, x0, u, cost=cost, native=native)
    xs = [x0]
    for t in range(T):
        xs.append(sim.step_state(xs[-1][None], u[t][None])[0])
    xs = np.array(xs)
    uc = np.clip(u, -TAU, TAU)
    tol = 1e-12 if native else 0.0
    np.testing.assert_allclose(wrapped(res.x[0, 0] - xs), 0.0, atol=tol)
    np.testing.assert_array_equal(res.u[0, 0], uc)
    if cost:
        assert res.cost[0, 0] == pytest.approx(float(sim.cost.total(xs, uc)), rel=1e-12)
    else:
        assert res.cost is None


def test_open_loop_of_no_controls_is_the_start():
    sim = pendulum()
    x0 = np.array([3.0, 0.1])
    res = open_loop(sim, x0, np.zeros((0, 1)), cost=True)
    np.testing.assert_array_equal(res.x[0, 0], x0[None])
    assert res.u.shape == (1, 1, 0, 1) and res.transitions == 0
    assert res.cost[0, 0] == pytest.approx(float(sim.cost.terminal(x0[None])[0]))


@pytest.mark.parametrize("path", ["native", "numpy"])
def test_batched_open_loop_replays_each_sequence_and_counts_it(path):
    """``open_loop`` of R control sequences (a sampling planner's candidates) gives, row by
    row, the hand-written replay of that sequence (controls clipped) and its cost, on the
    compiled path and on the ``step_state`` path; R * T transitions are counted once."""
    raw = pendulum()
    if path == "numpy":
        class NoNative:  # the same simulator without its compiled step
            def __getattr__(self, name):
                if name == "native_step":
                    raise AttributeError(name)
                return getattr(raw, name)
        base = NoNative()
    else:
        base = raw
    sim = counted(base)
    rng = np.random.default_rng(5)
    R, T = 4, 30
    U = rng.uniform(-2 * TAU, 2 * TAU, (R, T, 1))
    x0 = np.array([np.pi / 2, 0.3])
    run = open_loop(sim, x0, U, cost=True)
    assert run.x.shape == (R, 1, T + 1, 2) and sim.num_transitions == R * T == run.transitions
    zero = np.zeros((T, 1, 2))
    for r in range(R):
        ctrl = LinearGaussianController(zero, np.zeros((T, 1)), np.zeros((T + 1, 2)), U[r])
        xs, us = hand_closed_loop(raw, ctrl, x0, T)
        np.testing.assert_allclose(run.x[r, 0], xs, atol=1e-12)
        np.testing.assert_array_equal(run.u[r, 0], np.clip(U[r], -TAU, TAU))
        assert run.cost[r, 0] == pytest.approx(float(raw.cost.total(xs, us)), rel=1e-12)
