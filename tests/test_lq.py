"""The shared LQ records (gpslab.lq): LinearGaussianController, LQApproximation, quadratize,
quadratize_cost, and the unchecked constructors of gpslab._fastpath.

References: the controller law written out per row in the test, numpy's Cholesky/inverse
identities, a file round trip, central finite differences of the pendulum's ``step_state``
and cost computed here (one coordinate at a time), and a count of the rows the raw
simulator evaluated, taken by wrapping its ``step_state`` in the test.
"""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
from conftest import count_rows  # tests/ is on sys.path

import gpslab  # noqa: F401  (registers the env ids)
from gpslab import _fastpath
from gpslab.costs import Cost
from gpslab.lq import LinearGaussianController, LQApproximation, quadratize, quadratize_cost
from gpslab.serialization import load_arrays, save_arrays
from gpslab.simulator import counted

ENV_ID = "gpslab/Pendulum-track-state-v0"


def random_controller(rng, T=5, n=3, m=2, cov=True):
    K = rng.normal(size=(T, m, n))
    k = rng.normal(size=(T, m))
    x_ref = rng.normal(size=(T + 1, n))
    u_ref = rng.normal(size=(T, m))
    C = None
    if cov:
        L = rng.normal(size=(T, m, m))
        C = L @ np.swapaxes(L, 1, 2) + 0.1 * np.eye(m)
    return LinearGaussianController(K, k, x_ref, u_ref, C)


# ----------------------------------------------------------------- controller validation ----


def _args(rng, T=4, n=3, m=2):
    return dict(K=rng.normal(size=(T, m, n)), k=rng.normal(size=(T, m)),
                x_ref=rng.normal(size=(T + 1, n)), u_ref=rng.normal(size=(T, m)),
                cov=np.repeat(np.eye(m)[None], T, 0))


@pytest.mark.parametrize("field,bad,match", [
    ("K", np.zeros((4, 2, 4)), r"K must have shape \(4, 2, 3\)"),
    ("K", np.zeros((4, 3, 2)), r"K must have shape \(4, 2, 3\)"),
    ("k", np.zeros((4, 3)), r"k must have shape \(4, 2\)"),
    ("k", np.zeros(4), r"k must have shape \(4, 2\)"),
    ("x_ref", np.zeros((4, 3)), r"x_ref must have shape \(T\+1, n\) = \(5, 3\)"),
    ("x_ref", np.zeros(5), r"x_ref must have 2 dimension"),
    ("u_ref", np.zeros(4), r"u_ref must have 2 dimension"),
    ("cov", np.zeros((4, 3, 3)), r"cov must have shape \(4, 2, 2\)"),
    ("cov", np.eye(2), r"cov must have shape \(4, 2, 2\)"),
    ("k", np.full((4, 2), np.nan), r"k contains non-finite"),
    ("K", "abc", r"K must be array-like"),
])
def test_controller_rejects_bad_arrays_naming_them(field, bad, match):
    args = _args(np.random.default_rng(0))
    args[field] = bad
    with pytest.raises((ValueError, TypeError), match=match):
        LinearGaussianController(**args)


def test_controller_rejects_non_positive_definite_cov_naming_the_steps():
    args = _args(np.random.default_rng(0))
    cov = args["cov"].copy()
    cov[1] = [[1.0, 2.0], [2.0, 1.0]]  # eigenvalues 3, -1
    cov[3] = [[0.0, 0.0], [0.0, 1.0]]  # singular
    args["cov"] = cov
    with pytest.raises(ValueError, match=r"cov must be positive definite.*t = \[1, 3\]"):
        LinearGaussianController(**args)
    with pytest.raises(ValueError, match="give cov"):
        LinearGaussianController(args["K"], args["k"], args["x_ref"], args["u_ref"],
                                 chol=np.repeat(np.eye(2)[None], 4, 0))


def test_controller_derives_cholesky_and_inverse():
    rng = np.random.default_rng(1)
    c = random_controller(rng)
    for t in range(c.horizon):
        np.testing.assert_allclose(c.chol[t] @ c.chol[t].T, c.cov[t], rtol=1e-12, atol=1e-12)
        assert np.all(np.triu(c.chol[t], 1) == 0)  # lower triangular
        assert np.all(np.diag(c.chol[t]) > 0)
        np.testing.assert_allclose(c.inv_cov[t] @ c.cov[t], np.eye(2), atol=1e-10)
    # a slightly asymmetric cov is symmetrised
    cov = c.cov.copy()
    cov[:, 0, 1] += 1e-3
    c2 = c.with_covariance(cov)
    np.testing.assert_allclose(c2.cov, 0.5 * (cov + np.swapaxes(cov, 1, 2)))
    assert c.stochastic and not c.deterministic().stochastic
    assert (c.horizon, c.state_dim, c.action_dim) == (5, 3, 2)


# --------------------------------------------------------------------------- the control law ----


def _law(c, x, t, diff=None, eps=None):
    """u = u_ref_tc + k_tc + K_tc (x (-) ref) (+ chol_tc eps), tc = min(t, T-1), ref = x_ref_t
    before the horizon and x_ref_T from it on; one row at a time."""
    T = c.horizon
    tc = min(t, T - 1)
    ref = c.x_ref[t] if t < T else c.x_ref[T]
    dx = x - ref if diff is None else diff(x, ref)
    u = c.u_ref[tc] + c.k[tc] + c.K[tc] @ dx
    if eps is not None:
        u = u + c.chol[tc] @ eps
    return u


def test_mean_and_act_follow_the_law_including_past_the_horizon():
    rng = np.random.default_rng(2)
    c = random_controller(rng)
    T, B = c.horizon, 6
    x = rng.normal(size=(B, 3))
    eps = rng.normal(size=(B, 2))
    for t in range(T + 3):  # scalar times, some past the horizon
        want = np.array([_law(c, x[b], t) for b in range(B)])
        np.testing.assert_allclose(c.mean(x, t), want, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(c.act(x, t), want, rtol=1e-13, atol=1e-13)
        want_e = np.array([_law(c, x[b], t, eps=eps[b]) for b in range(B)])
        np.testing.assert_allclose(c.act(x, t, eps), want_e, rtol=1e-13, atol=1e-13)
    ts = np.array([0, 4, 5, 9, 2, 1])  # a time per row
    want = np.array([_law(c, x[b], ts[b], eps=eps[b]) for b in range(B)])
    np.testing.assert_allclose(c.act(x, ts, eps), want, rtol=1e-13, atol=1e-13)
    # one state (n,) gives one row
    np.testing.assert_allclose(c.mean(x[0], 3), _law(c, x[0], 3)[None], rtol=1e-13)
    # a deterministic controller ignores eps
    d = c.deterministic()
    np.testing.assert_array_equal(d.act(x, 2, eps), d.mean(x, 2))
    np.testing.assert_array_equal(d.noise(eps, 2), np.zeros_like(eps))


def test_mean_uses_the_given_state_difference():
    sim = gymnasium.make(ENV_ID).unwrapped
    rng = np.random.default_rng(3)
    c = random_controller(rng, n=2, m=1)
    x = np.array([[3.1, 0.0], [-3.1, 0.5]])  # angles across the +-pi seam from x_ref
    c = LinearGaussianController(c.K, c.k, np.tile([np.pi, 0.0], (c.horizon + 1, 1)), c.u_ref)
    for t in (0, 4, 7):
        want = np.array([_law(c, x[b], t, diff=sim.state_difference) for b in range(2)])
        got = c.mean(x, t, state_difference=sim.state_difference)
        np.testing.assert_allclose(got, want, rtol=1e-13)
        # wrapped: both rows are within 0.05 rad of x_ref, so the plain difference differs
        assert not np.allclose(c.mean(x, t), got)


def test_with_step_scales_only_the_feed_forward_term():
    rng = np.random.default_rng(4)
    c = random_controller(rng)
    s = c.with_step(0.25)
    np.testing.assert_array_equal(s.k, 0.25 * c.k)
    for name in ("K", "x_ref", "u_ref", "cov", "chol"):
        np.testing.assert_array_equal(getattr(s, name), getattr(c, name))
    np.testing.assert_allclose(s.inv_cov, c.inv_cov, rtol=1e-12)
    x = rng.normal(size=(3, 3))
    np.testing.assert_allclose(s.mean(x, 1) - c.mean(x, 1), np.tile(-0.75 * c.k[1], (3, 1)),
                               atol=1e-12)
    d = c.deterministic().with_step(0.0)
    assert d.cov is None and d.chol is None and np.all(d.k == 0)
    assert c.k.any()  # the original is unchanged


def test_to_arrays_from_arrays_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    for c in (random_controller(rng), random_controller(rng, cov=False)):
        arrays = c.to_arrays(prefix="c1/")
        assert set(arrays) == {"c1/K", "c1/k", "c1/x_ref", "c1/u_ref"} | (
            {"c1/cov"} if c.stochastic else set())
        path = save_arrays(tmp_path / "ctrl", arrays, kind="test")
        loaded, _ = load_arrays(path, kind="test")
        back = LinearGaussianController.from_arrays(loaded, prefix="c1/")
        for name in ("K", "k", "x_ref", "u_ref", "cov", "chol", "inv_cov"):
            a, b = getattr(c, name), getattr(back, name)
            assert (a is None) == (b is None), name
            if a is not None:
                np.testing.assert_array_equal(a, b)
    arrays = c.to_arrays()
    del arrays["x_ref"]
    with pytest.raises(ValueError, match=r"\['x_ref'\] are missing"):
        LinearGaussianController.from_arrays(arrays)
    arrays = c.to_arrays()
    arrays["k"] = arrays["k"][:, :1]
    with pytest.raises(ValueError, match="k must have shape"):
        LinearGaussianController.from_arrays(arrays)


# --------------------------------------------------------------------------- LQApproximation ----

T_, N_, M_ = 4, 3, 2
LQ_SHAPES = {"x_ref": (T_ + 1, N_), "u_ref": (T_, M_), "fx": (T_, N_, N_), "fu": (T_, N_, M_),
             "lx": (T_, N_), "lu": (T_, M_), "lxx": (T_, N_, N_), "luu": (T_, M_, M_),
             "lux": (T_, M_, N_), "vx": (N_,), "vxx": (N_, N_), "fc": (T_, N_), "l": (T_,),
             "fxx": (T_, N_, N_, N_), "fuu": (T_, N_, M_, M_), "fux": (T_, N_, M_, N_),
             "dyn_cov": (T_, N_, N_)}


def _lq_fields():
    return {name: np.zeros(shape) for name, shape in LQ_SHAPES.items()}


@pytest.mark.parametrize("name", [k for k in LQ_SHAPES if k != "u_ref"])
def test_lq_approximation_shape_errors_name_the_field(name):
    fields = _lq_fields()
    shape = LQ_SHAPES[name]
    # x_ref defines n (its last axis) and must have T + 1 rows; the others get a wrong last axis
    fields[name] = np.zeros((T_ + 2, N_) if name == "x_ref" else shape[:-1] + (shape[-1] + 1,))
    with pytest.raises(ValueError, match=rf"LQApproximation\.{name} must have shape"):
        LQApproximation(**fields)


def test_lq_approximation_accepts_lists_and_reports_sizes():
    fields = {k: v.tolist() for k, v in _lq_fields().items()}
    lq = LQApproximation(**fields, l_final=3)
    assert (lq.horizon, lq.state_dim, lq.action_dim) == (T_, N_, M_)
    assert lq.second_order and isinstance(lq.l_final, float)
    assert all(type(getattr(lq, k)) is np.ndarray for k in LQ_SHAPES)
    first = lq.replace(fxx=None, fuu=None, fux=None)
    assert not first.second_order and lq.second_order


# ------------------------------------------------------------------------------ quadratize ----


def _fd_jac(f, z, h):
    """Central differences of f (d,) -> (p,) at z, one coordinate at a time: (p, d)."""
    cols = []
    for j in range(z.shape[0]):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((f(z + e) - f(z - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def _fd_hess(f, z, h):
    """Second central differences of f (d,) -> (p,) at z, entry by entry: (p, d, d)."""
    d = z.shape[0]
    E = np.eye(d) * h
    H = [[(f(z + E[i] + E[j]) - f(z + E[i] - E[j]) - f(z - E[i] + E[j]) + f(z - E[i] - E[j]))
          / (4 * h * h) for j in range(d)] for i in range(d)]
    return np.moveaxis(np.array(H), -1, 0)


def _pendulum(integrator):
    # intermediate cost: the running cost depends on the state too
    return gymnasium.make(ENV_ID, cost="intermediate", horizon=137, max_torque=5.0,
                          integrator=integrator).unwrapped


def _rollout(sim, x0, u):
    xs = [x0]
    for t in range(u.shape[0]):
        xs.append(sim.step_state(xs[-1][None], u[t][None])[0])
    return np.array(xs)


def _assert_cost_fields_match_fd(lq, cost, x, u) -> None:
    """The cost fields of an LQ record (lx ... lux, l; vx, vxx, l_final) against central
    differences of ``cost`` computed here."""
    T = u.shape[0]
    for t in range(T):
        z = np.concatenate([x[t], u[t]])

        def run(zz, t=t):
            return np.atleast_1d(cost.running(zz[None, :2], zz[None, 2:], np.array([t]))[0])

        g, H = _fd_jac(run, z, 1e-5)[0], _fd_hess(run, z, 1e-3)[0]
        np.testing.assert_allclose(lq.lx[t], g[:2], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(lq.lu[t], g[2:], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(lq.lxx[t], H[:2, :2], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(lq.luu[t], H[2:, 2:], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(lq.lux[t], H[2:, :2], rtol=1e-5, atol=1e-7)
        assert lq.l[t] == pytest.approx(run(z)[0], rel=1e-14)

    def term(xx):
        return np.atleast_1d(cost.terminal(xx[None])[0])

    np.testing.assert_allclose(lq.vx, _fd_jac(term, x[T], 1e-5)[0], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(lq.vxx, _fd_hess(term, x[T], 1e-3)[0], rtol=1e-5, atol=1e-6)
    assert lq.l_final == pytest.approx(term(x[T])[0], rel=1e-14)


@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_quadratize_equals_finite_differences(integrator):
    sim = _pendulum(integrator)
    rng = np.random.default_rng(6)
    T = 8
    u = rng.uniform(-3, 3, (T, 1))  # inside the torque limit; speeds stay far below 7 rad/s
    x = _rollout(sim, np.array([1.2, 0.4]), u)
    lq = quadratize(sim, x, u, second_order=True)
    cost = sim.cost

    def f(z):  # the transition of one point, wrapped difference taken about f(x_t, u_t)
        return sim.step_state(z[None, :2], z[None, 2:])[0]

    for t in range(T):
        z = np.concatenate([x[t], u[t]])
        f0 = f(z)
        J = _fd_jac(lambda zz, f0=f0: sim.state_difference(f(zz), f0), z, 1e-6)
        np.testing.assert_allclose(lq.fx[t], J[:, :2], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(lq.fu[t], J[:, 2:], rtol=1e-6, atol=1e-8)
        H = _fd_hess(lambda zz, f0=f0: sim.state_difference(f(zz), f0), z, 3e-3)  # (n, d, d)
        # analytic (semi-implicit) or the library's nested finite differences (RK4, whose
        # rounding noise is ~ 1e-16 / (1e-4 * 1e-5) ~ 1e-7)
        tol = dict(rtol=1e-5, atol=1e-9) if integrator == "semi_implicit" else \
            dict(rtol=1e-3, atol=1e-6)
        np.testing.assert_allclose(lq.fxx[t], H[:, :2, :2], **tol)
        np.testing.assert_allclose(lq.fuu[t], H[:, 2:, 2:], **tol)
        np.testing.assert_allclose(lq.fux[t], H[:, 2:, :2], **tol)


    _assert_cost_fields_match_fd(lq, cost, x, u)
    np.testing.assert_array_equal(lq.x_ref, x)
    np.testing.assert_array_equal(lq.u_ref, u)
    # first order only: the same Jacobians, no DDP terms
    lq1 = quadratize(sim, x, u)
    assert not lq1.second_order and lq1.fc is None
    np.testing.assert_array_equal(lq1.fx, lq.fx)
    # FD and the env's analytic Jacobians agree where the env has them
    if integrator == "semi_implicit":
        fd = quadratize(sim, x, u, derivatives="fd")
        np.testing.assert_allclose(fd.fx, lq.fx, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(fd.fu, lq.fu, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_quadratize_counts_transitions(integrator):
    raw = count_rows(_pendulum(integrator))
    T, n, m = 7, 2, 1
    u = np.full((T, 1), 1.0)
    x = _rollout(raw, np.array([0.5, 0.0]), u)
    raw.rows_evaluated = 0
    sim = counted(raw)
    quadratize(sim, x, u, derivatives="fd")
    assert sim.num_transitions == raw.rows_evaluated == T * 2 * (n + m)
    sim = counted(raw)
    raw.rows_evaluated = 0
    quadratize(sim, x, u, derivatives="fd", second_order=True)  # + T * 4 (n + m)^2 for DDP
    assert sim.num_transitions == raw.rows_evaluated == T * 2 * (n + m) + T * 4 * (n + m) ** 2
    sim = counted(raw)
    raw.rows_evaluated = 0
    quadratize(sim, x, u)  # auto: analytic (no transitions) where the env has them, else FD
    expected = 0 if integrator == "semi_implicit" else T * 2 * (n + m)
    assert sim.num_transitions == raw.rows_evaluated == expected


def test_quadratize_counts_simulating_env_jacobians_on_superball():
    """SUPERball's own Jacobians simulate (``jacobian_transitions`` per point); FD costs
    T 2 (n + m) rows of step_state."""
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0")
    env.reset(seed=0)
    raw = count_rows(env.unwrapped)
    n, m, T = raw.state_dim, raw.action_dim, 2
    u = np.tile(0.5 * (raw.action_low + raw.action_high), (T, 1))
    x = _rollout(raw, raw.get_state(), u)
    raw.rows_evaluated = 0
    sim = counted(raw)
    lq = quadratize(sim, x, u, derivatives="env")
    assert sim.num_transitions == T * raw.jacobian_transitions > 0
    assert raw.rows_evaluated == 0
    assert lq.fx.shape == (T, n, n) and lq.fu.shape == (T, n, m)
    sim = counted(raw)
    quadratize(sim, x, u, derivatives="fd")
    assert sim.num_transitions == raw.rows_evaluated == T * 2 * (n + m)


# ------------------------------------------------------------------------ quadratize_cost ----


def test_quadratize_cost_equals_finite_differences_and_quadratize():
    """The cost fields against central differences of the cost computed here, and against
    quadratize's (the same expansion); the dynamics fields are zero."""
    sim = _pendulum("semi_implicit")
    rng = np.random.default_rng(8)
    T = 6
    u = rng.uniform(-3, 3, (T, 1))
    x = _rollout(sim, np.array([0.7, -0.3]), u)
    cq = quadratize_cost(sim.cost, x, u)
    _assert_cost_fields_match_fd(cq, sim.cost, x, u)
    assert not np.any(cq.fx) and not np.any(cq.fu) and cq.fx.shape == (T, 2, 2)
    assert cq.fc is None and not cq.second_order
    full = quadratize(sim, x, u)
    for name in ("x_ref", "u_ref", "l", "lx", "lu", "lxx", "luu", "lux", "vx", "vxx"):
        np.testing.assert_array_equal(getattr(cq, name), getattr(full, name), err_msg=name)
    assert cq.l_final == full.l_final
    assert np.any(full.fx)


class _TimeWeightedCost(Cost):
    """l = (1 + t) x_0^2 + u_0^2: a running cost that depends on the time index."""

    state_dim, action_dim = 2, 1

    def running(self, x, u, t):
        return (1.0 + t) * x[:, 0] ** 2 + u[:, 0] ** 2


def test_quadratize_cost_takes_the_time_indices():
    """``t`` reaches the running cost (default 0..T-1)."""
    T = 5
    x = np.linspace(0.1, 0.5, 2 * (T + 1)).reshape(T + 1, 2)
    u = np.full((T, 1), 0.5)
    cost = _TimeWeightedCost()
    t = np.arange(T) + 100
    shifted = quadratize_cost(cost, x, u, t)
    np.testing.assert_allclose(shifted.lxx[:, 0, 0], 2.0 * (1.0 + t), rtol=1e-6)
    np.testing.assert_allclose(shifted.l, (1.0 + t) * x[:-1, 0] ** 2 + 0.25, rtol=1e-14)
    np.testing.assert_allclose(quadratize_cost(cost, x, u).lxx[:, 0, 0], 2.0 * (1.0 + np.arange(T)),
                               rtol=1e-6)


def test_quadratize_cost_names_bad_shapes():
    sim = _pendulum("semi_implicit")
    x, u = np.zeros((4, 2)), np.zeros((4, 1))
    with pytest.raises(ValueError, match=r"x must have shape \(T\+1, n\)"):
        quadratize_cost(sim.cost, x, u)

    class Wrong:
        def running_derivatives(self, x, u, t):
            d = sim.cost.running_derivatives(x, u, t)
            return d._replace(luu=d.luu[:, 0])

        def terminal_derivatives(self, x):
            return sim.cost.terminal_derivatives(x)

    with pytest.raises(ValueError, match=r"luu \(3, 1\) \(expected \(3, 1, 1\)\)"):
        quadratize_cost(Wrong(), np.zeros((4, 2)), np.zeros((3, 1)))


# ------------------------------------------------------------------- the unchecked records ----


def test_unchecked_records_equal_the_checked_constructors():
    """gpslab._fastpath.unchecked gives the record the checked constructor gives from the
    same (already float64, contiguous) arrays, defaults included; a missing field is named."""
    rng = np.random.default_rng(3)
    ctrl = random_controller(rng, cov=False)
    fast = LinearGaussianController._trusted(ctrl.K, ctrl.k, ctrl.x_ref, ctrl.u_ref)
    assert type(fast) is LinearGaussianController
    for f in dataclasses.fields(LinearGaussianController):
        a, b = getattr(fast, f.name), getattr(ctrl, f.name)
        assert (a is None and b is None) or np.array_equal(a, b), f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.k = ctrl.k  # still frozen
    sim = _pendulum("semi_implicit")
    u = np.full((4, 1), 0.3)
    x = _rollout(sim, np.array([0.2, 0.0]), u)
    lq = quadratize(sim, x, u)
    checked = LQApproximation(**{f.name: getattr(lq, f.name)
                                 for f in dataclasses.fields(LQApproximation)})
    for f in dataclasses.fields(LQApproximation):
        a, b = getattr(lq, f.name), getattr(checked, f.name)
        assert (a is None and b is None) or np.array_equal(a, b), f.name
    with pytest.raises(TypeError, match=r"missing fields \['u_ref'\]"):
        _fastpath.unchecked(LinearGaussianController, {"K": ctrl.K, "k": ctrl.k, "x_ref": ctrl.x_ref})
