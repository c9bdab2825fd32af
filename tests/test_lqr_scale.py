"""Scale-robustness of gpslab.algos.lqr: definiteness, symmetry, stabilisability and
detectability are judged relative to the problem's own scale, and no solver returns NaN/inf;
the iLQR backward pass repairs or reports a singular / indefinite Q_uu at any weight scale.

References (independent of the code under test): python-control's ``dlqr``/``lqr`` and scipy's
Riccati and Lyapunov solvers. Where a reference is itself inaccurate (Q and R decades apart,
scipy's pencil solver loses digits) gains are compared through the closed-loop cost they
achieve, evaluated by a Lyapunov solve: a second-order measure that a flat direction of the
cost cannot fool, and that the better of two gains passes.
"""

from __future__ import annotations

import re
import warnings

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpslab.algos.lqr import (
    LQRConvergenceError,
    affine_lqr,
    continuous_finite_lqr,
    continuous_infinite_lqr,
    finite_horizon_lqr,
    infinite_horizon_lqr,
    is_detectable,
    is_stabilizable,
    stochastic_lqr,
    time_varying_lqr,
    value_iteration_lqr,
)
from gpslab.backward import backward_pass, backward_pass_reference
from gpslab.lq import LQApproximation

# a discretised double integrator (dt = 0.1): two modes at lambda = 1, controllable
A = np.array([[1.0, 0.1], [0.0, 1.0]])
B = np.array([[0.005], [0.1]])
AC = np.array([[0.0, 1.0], [0.0, 0.0]])  # its continuous-time version
BC = np.array([[0.0], [1.0]])
I2, I1 = np.eye(2), np.eye(1)


def dlqr(A, B, Q, R):
    """python-control's discrete gain in gpslab's sign convention (u = K x)."""
    return -np.asarray(control.dlqr(A, B, Q, R)[0])


def clqr(A, B, Q, R):
    return -np.asarray(control.lqr(A, B, Q, R)[0])


def closed_loop_cost(A, B, Q, R, K, x0, continuous=False, *, magnitude=False):
    """Infinite-horizon cost of u = K x from x0 (a Lyapunov solve), inf if K does not stabilise.

    ``magnitude=True`` returns the same sum with every stage cost replaced by the bound
    ``||Q|| |x|^2 + ||R|| |u|^2``: the size of the terms whose round-off the cost carries
    (``u^T R u`` of a rotated R with eigenvalues 1e-8..1e8 cancels ~16 digits)."""
    Acl = A + B @ K
    lam = np.linalg.eigvals(Acl)
    if (np.max(lam.real) >= 0) if continuous else (np.max(np.abs(lam)) >= 1):
        return np.inf
    if magnitude:
        W = np.linalg.norm(Q, 2) * np.eye(len(x0)) + np.linalg.norm(R, 2) * K.T @ K
    else:
        W = Q + K.T @ R @ K
    P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -W) if continuous else \
        scipy.linalg.solve_discrete_lyapunov(Acl.T, W)
    return float(x0 @ P @ x0)


# ---------------------------------------------------------------------------------------------
# The cases of the issue, one by one
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("c", [1e-12, 1e-6, 1e6, 1e12])
def test_common_scale_of_q_and_r_changes_no_gain(c):
    """Q = R = c I has the gains of Q = R = I (1e-12 I used to be 'not positive definite')."""
    K_ref = dlqr(A, B, I2, I1)
    for solve in (infinite_horizon_lqr, value_iteration_lqr):
        sol = solve(A, B, c * I2, c * I1)
        assert np.allclose(sol.K, K_ref, rtol=1e-8, atol=0)
        assert np.allclose(sol.P / c, solve(A, B, I2, I1).P, rtol=1e-8)
    assert np.allclose(continuous_infinite_lqr(AC, BC, c * I2, c * I1).K,
                       clqr(AC, BC, I2, I1), rtol=1e-8)
    fin = finite_horizon_lqr(A, B, c * I2, c * I1, c * I2, 300)
    assert np.allclose(fin.K[0], K_ref, rtol=1e-8)
    cont = continuous_finite_lqr(AC, BC, c * I2, c * I1, c * I2, 20.0, num=3)
    assert np.allclose(cont.K[0], clqr(AC, BC, I2, I1), rtol=1e-7)


def test_value_iteration_at_tiny_scale_is_not_stopped_after_one_step():
    """The stopping test was ``change <= tol * max(1, max|P|)``: with P ~ 1e-12 it stopped at
    once, on the gain of P = Q."""
    sol = value_iteration_lqr(A, B, 1e-12 * I2, 1e-12 * I1)
    assert sol.n_iter > 10
    assert np.allclose(sol.K, dlqr(A, B, I2, I1), rtol=1e-8)


def test_small_state_weight_is_detectable():
    Q = 1e-8 * I2  # was "(Q, A) is not detectable"
    assert is_detectable(Q, A)
    assert np.allclose(infinite_horizon_lqr(A, B, Q, I1).K, dlqr(A, B, Q, I1), rtol=1e-7)
    assert np.allclose(value_iteration_lqr(A, B, Q, I1).K, dlqr(A, B, Q, I1), rtol=1e-6)
    assert np.allclose(continuous_infinite_lqr(AC, BC, Q, I1).K, clqr(AC, BC, Q, I1),
                       rtol=1e-7)


def test_small_input_matrix_is_stabilisable():
    Bs = np.array([[0.0], [1e-8]])  # was "(A, B) is not stabilisable"
    assert is_stabilizable(A, Bs) and is_stabilizable(AC, Bs, continuous=True)
    x0 = np.array([1.0, -0.5])
    K = infinite_horizon_lqr(A, Bs, I2, I1).K
    K_ref = dlqr(A, Bs, I2, I1)
    assert np.allclose(K, K_ref, rtol=1e-6)
    assert closed_loop_cost(A, Bs, I2, I1, K, x0) == pytest.approx(
        closed_loop_cost(A, Bs, I2, I1, K_ref, x0), rel=1e-8)
    Kc = continuous_infinite_lqr(AC, Bs, I2, I1).K
    assert np.allclose(Kc, clqr(AC, Bs, I2, I1), rtol=1e-6)


@pytest.mark.parametrize("c", [1e-10, 1.0, 1e10])
def test_uncontrollable_or_unseen_modes_are_refused_at_every_scale(c):
    Au = np.diag([2.0, 0.5])
    for solve in (infinite_horizon_lqr, value_iteration_lqr):
        with pytest.raises(ValueError, match="not stabilisable"):
            solve(Au, c * np.array([[0.0], [1.0]]), I2, I1)
        with pytest.raises(ValueError, match="not detectable"):
            solve(Au, np.array([[1.0], [0.0]]), c * np.diag([0.0, 1.0]), I1)
    with pytest.raises(ValueError, match="not stabilisable"):
        continuous_infinite_lqr(np.diag([0.5, -1.0]), c * np.array([[0.0], [1.0]]), I2, I1)
    # relative in the time unit too: rescaling a continuous A keeps the verdict
    assert not is_stabilizable(c * np.diag([0.5, -1.0]), np.array([[0.0], [1.0]]),
                               continuous=True)


def test_definiteness_is_relative_to_the_matrix():
    # a tiny indefinite Q used to pass as PSD (tolerance 1e-9 absolute)
    with pytest.raises(ValueError, match=r"^Q must be positive semi-definite"):
        infinite_horizon_lqr(A, B, 1e-12 * np.diag([1.0, -1.0]), I1)
    with pytest.raises(ValueError, match=r"^R must be positive definite"):
        finite_horizon_lqr(A, B, I2, 0.0 * I1, I2, 5)
    # widely spread but exactly positive definite R: solved as python-control does
    Bw = np.array([[0.005, 0.0], [0.1, 1.0]])
    Rw = np.diag([1e-8, 1e8])
    x0 = np.array([1.0, 1.0])
    K = infinite_horizon_lqr(A, Bw, I2, Rw).K
    assert closed_loop_cost(A, Bw, I2, Rw, K, x0) == pytest.approx(
        closed_loop_cost(A, Bw, I2, Rw, dlqr(A, Bw, I2, Rw), x0), rel=1e-8)


# every solver that takes a symmetric weight, on two-input systems (R is 2 x 2)
B2 = np.array([[0.005, 0.0], [0.1, 0.05]])
BC2 = np.array([[0.0, 0.3], [1.0, 0.0]])


def _solvers(Q, R, Q_N):
    N = 50
    return {
        "finite_horizon_lqr": lambda: finite_horizon_lqr(A, B2, Q, R, Q_N, N).K[0],
        "value_iteration_lqr": lambda: value_iteration_lqr(A, B2, Q, R).K,
        "infinite_horizon_lqr": lambda: infinite_horizon_lqr(A, B2, Q, R).K,
        "continuous_infinite_lqr": lambda: continuous_infinite_lqr(AC, BC2, Q, R).K,
        "continuous_finite_lqr": lambda: continuous_finite_lqr(AC, BC2, Q, R, Q_N, 2.0,
                                                               num=2).K[0],
        "stochastic_lqr": lambda: stochastic_lqr(A, B2, Q, R, Q_N, I2, N).K[0],
        "time_varying_lqr": lambda: time_varying_lqr(np.stack([A] * N), np.stack([B2] * N),
                                                     Q, R, Q_N).K[0],
        "affine_lqr": lambda: affine_lqr(A, B2, np.zeros(2), Q, R, Q_N, N=N).K[0],
    }


@pytest.mark.parametrize("eps", [1e-13, 1e-11, 1e-10, 1e-9])
@pytest.mark.parametrize("which", ["Q", "R", "Q_N"])
def test_round_off_asymmetry_is_removed_by_every_solver(eps, which):
    """Q asymmetric by 1e-13..1e-9 passed the check, then failed inside scipy ("Matrix q
    should be symmetric"), or was used as given by the Riccati recursions."""
    exact = {"Q": I2, "R": np.array([[2.0, 0.3], [0.3, 1.0]]), "Q_N": 3 * I2}
    skewed = {k: v.copy() for k, v in exact.items()}
    skewed[which][0, 1] += eps * np.max(np.abs(exact[which]))
    want = {k: f() for k, f in _solvers(**exact).items()}
    for k, f in _solvers(**skewed).items():
        got = f()
        assert np.all(np.isfinite(got)), k
        # the symmetrised matrix differs from the exact one by eps / 2: gains by ~eps
        assert np.max(np.abs(got - want[k])) <= 1e-7 * np.max(np.abs(want[k])), k
    # and the reference agrees with python-control on the exact matrices
    assert np.allclose(want["infinite_horizon_lqr"], dlqr(A, B2, exact["Q"], exact["R"]),
                       rtol=1e-8)


@pytest.mark.parametrize("name", ["Q", "R", "Q_N", "Q_f", "P0", "W"])
def test_asymmetry_beyond_round_off_is_refused_naming_the_argument(name):
    bad = np.array([[1.0, 1e-7], [0.0, 1.0]])
    calls = {
        "Q": lambda: value_iteration_lqr(A, B, bad, I1),
        "R": lambda: finite_horizon_lqr(A, np.hstack([B, B]), I2, bad, I2, 5),
        "Q_N": lambda: finite_horizon_lqr(A, B, I2, I1, bad, 5),
        "Q_f": lambda: continuous_finite_lqr(AC, BC, I2, I1, bad, 1.0),
        "P0": lambda: value_iteration_lqr(A, B, I2, I1, P0=bad),
        "W": lambda: stochastic_lqr(A, B, I2, I1, I2, bad, 5),
    }
    msg = rf"^{re.escape(name)} must be symmetric: max \|{re.escape(name)} - " \
          rf"{re.escape(name)}\^T\| = 1e-07 exceeds 1e-09"
    with pytest.raises(ValueError, match=msg):
        calls[name]()
    # the same asymmetry relative to a matrix 1e8 times larger is round-off, accepted
    if name in ("Q", "Q_N", "P0", "W"):
        calls_big = {"Q": lambda: value_iteration_lqr(A, B, 1e8 * I2 + bad - I2, I1),
                     "Q_N": lambda: finite_horizon_lqr(A, B, I2, I1, 1e8 * I2 + bad - I2, 5),
                     "P0": lambda: value_iteration_lqr(A, B, I2, I1, P0=1e8 * I2 + bad - I2),
                     "W": lambda: stochastic_lqr(A, B, I2, I1, I2, 1e8 * I2 + bad - I2, 5)}
        assert np.all(np.isfinite(calls_big[name]().K))


def test_time_varying_weights_are_judged_one_matrix_at_a_time():
    Q = np.stack([I2, 1e-12 * I2, 1e12 * I2, I2])
    R = np.stack([I1, 1e-12 * I1, I1, 1e12 * I1])
    sol = time_varying_lqr(np.stack([A] * 4), np.stack([B] * 4), Q, R, I2)
    assert np.all(np.isfinite(sol.K))
    bad = Q.copy()
    bad[2, 0, 1] += 1e4  # 1e-8 relative to that matrix: refused, and the step is named
    with pytest.raises(ValueError, match=r"^Q must be symmetric at index \(2,\)"):
        time_varying_lqr(np.stack([A] * 4), np.stack([B] * 4), bad, R, I2)


def test_finite_horizon_overflow_is_an_error_not_nan():
    """An uncontrollable mode at lambda = 10 over 400 steps: P ~ 10^800 overflows; the gains
    used to come back as NaN."""
    Au = np.diag([10.0, 0.5])
    Bu = np.array([[0.0], [1.0]])
    with pytest.raises(LQRConvergenceError, match=r"overflowed at t=\d+ of N=400"):
        finite_horizon_lqr(Au, Bu, I2, I1, I2, 400)
    assert np.all(np.isfinite(finite_horizon_lqr(Au, Bu, I2, I1, I2, 100).K))


def test_continuous_finite_horizon_stiff_weights_finish():
    """Q / R = 1e16 makes the Riccati ODE stiff (rates ~ 1e8 / s): the default integrator must
    finish, and reach the CARE gain when started from it."""
    Q, R = 1e8 * I2, 1e-8 * I1
    P_inf = scipy.linalg.solve_continuous_are(AC, BC, Q, R)
    sol = continuous_finite_lqr(AC, BC, Q, R, P_inf, 1.0, num=3)
    assert np.allclose(sol.K, clqr(AC, BC, Q, R), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Properties over random problems, weights spanning 1e-8..1e8
# ---------------------------------------------------------------------------------------------
def _weights(rng, k, log_w, rotate):
    """A (k, k) PD weight with eigenvalues 10**log_w, rotated by a random orthogonal matrix."""
    W = np.diag(10.0 ** np.asarray(log_w[:k]))
    if rotate:
        V, _ = np.linalg.qr(rng.normal(size=(k, k)))
        W = V @ W @ V.T
        W = 0.5 * (W + W.T)  # python-control refuses any asymmetry at all
    return W


def random_lq(seed, n, m, log_q, log_r, rotate, continuous=False):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    radius = rng.uniform(0.3, 1.6)
    A *= radius / max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1e-3)
    if continuous:
        A -= rng.uniform(0.0, 1.0) * np.eye(n)  # some modes with Re > 0, some stable
    B = rng.normal(size=(n, m))
    Q = _weights(rng, n, log_q, rotate)
    R = _weights(rng, m, log_r, rotate)
    return A, B, Q, R, rng.normal(size=n)


_LOG_W = st.lists(st.floats(-8.0, 8.0, allow_nan=False), min_size=4, max_size=4)
_PROBLEM = dict(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), m=st.integers(1, 3),
                log_q=_LOG_W, log_r=_LOG_W, rotate=st.booleans())
_SETTINGS = settings(max_examples=25, deadline=None,
                     suppress_health_check=[HealthCheck.too_slow])


def _reference(solve, *args):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return solve(*args)
    except Exception:  # noqa: BLE001 - "where the reference solves"
        return None


def _assert_matches(A, B, Q, R, x0, K, K_ref, continuous=False):
    """K is as good as the reference: no NaN, stabilising, and the closed-loop cost from x0
    within 1e-6 of the reference gain's (cost is second order in the gain's error)."""
    assert np.all(np.isfinite(K))
    J = closed_loop_cost(A, B, Q, R, K, x0, continuous)
    J_ref = closed_loop_cost(A, B, Q, R, K_ref, x0, continuous)
    assert np.isfinite(J)
    round_off = 1e-10 * closed_loop_cost(A, B, Q, R, K, x0, continuous, magnitude=True)
    assert J <= J_ref * (1 + 1e-6) + round_off
    # and equal gains where the weights are within four decades of each other, where the
    # references are accurate to many digits
    logs = np.log10(np.concatenate([np.linalg.eigvalsh(Q), np.linalg.eigvalsh(R)]))
    if logs.max() - logs.min() <= 4:
        assert np.allclose(K, K_ref, rtol=1e-6, atol=1e-9 * np.abs(K_ref).max())


@_SETTINGS
@given(**_PROBLEM)
def test_discrete_infinite_horizon_never_nan_and_matches_python_control(seed, n, m, log_q,
                                                                       log_r, rotate):
    A, B, Q, R, x0 = random_lq(seed, n, m, log_q, log_r, rotate)
    K_ref = _reference(dlqr, A, B, Q, R)
    sol = infinite_horizon_lqr(A, B, Q, R)  # stabilisable: B is random
    assert np.all(np.isfinite(sol.P))
    if K_ref is not None:
        _assert_matches(A, B, Q, R, x0, sol.K, K_ref)
    assert np.max(np.abs(np.linalg.eigvals(A + B @ sol.K))) < 1


@_SETTINGS
@given(**_PROBLEM)
def test_value_iteration_never_nan_and_matches_python_control(seed, n, m, log_q, log_r,
                                                             rotate):
    A, B, Q, R, x0 = random_lq(seed, n, m, log_q, log_r, rotate)
    try:
        sol = value_iteration_lqr(A, B, Q, R, tol=1e-11, max_iter=20_000)
    except LQRConvergenceError as exc:
        # the documented round-off floor: an ill-conditioned R + B^T P B
        assert "did not converge" in str(exc)
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
        assert np.linalg.cond(R + B.T @ P @ B) > 1e9
        return
    K_ref = _reference(dlqr, A, B, Q, R)
    if K_ref is not None:
        _assert_matches(A, B, Q, R, x0, sol.K, K_ref)
    assert np.all(np.isfinite(sol.P))


@_SETTINGS
@given(**_PROBLEM)
def test_continuous_infinite_horizon_never_nan_and_matches_python_control(seed, n, m, log_q,
                                                                         log_r, rotate):
    A, B, Q, R, x0 = random_lq(seed, n, m, log_q, log_r, rotate, continuous=True)
    K_ref = _reference(clqr, A, B, Q, R)
    try:
        sol = continuous_infinite_lqr(A, B, Q, R)
    except LQRConvergenceError:
        # only where the reference fails too (a rotated R of condition ~1e16: "numerically
        # singular"); a diagonal one is rescaled to I and solved
        assert K_ref is None and np.linalg.cond(R) > 1e12
        return
    assert np.all(np.isfinite(sol.P))
    if K_ref is not None:
        _assert_matches(A, B, Q, R, x0, sol.K, K_ref, continuous=True)


@_SETTINGS
@given(**_PROBLEM, N=st.integers(1, 60))
def test_finite_horizon_never_nan_and_is_optimal(seed, n, m, log_q, log_r, rotate, N):
    A, B, Q, R, x0 = random_lq(seed, n, m, log_q, log_r, rotate)
    # started from the DARE solution, the backward recursion stays at its fixed point: every
    # K[t] is the stationary gain (scipy's P, polished through the Lyapunov cost)
    P_inf = scipy.linalg.solve_discrete_are(A, B, Q, R)
    sol = finite_horizon_lqr(A, B, Q, R, 0.5 * (P_inf + P_inf.T), N)
    assert np.all(np.isfinite(sol.K)) and np.all(np.isfinite(sol.P))
    K_ref = _reference(dlqr, A, B, Q, R)
    if K_ref is not None:
        for t in (0, N - 1):
            _assert_matches(A, B, Q, R, x0, sol.K[t], K_ref)
    # with any other terminal weight: the policy's rollout cost equals x0^T P[0] x0 and no
    # open-loop alternative (zero control, the stationary policy) does better
    Q_N = _weights(np.random.default_rng(seed + 1), n, log_q[::-1], rotate)
    sol = finite_horizon_lqr(A, B, Q, R, Q_N, N)
    assert np.all(np.isfinite(sol.K))

    nq, nr, nqn = (np.linalg.norm(M, 2) for M in (Q, R, Q_N))

    def rollout(policy):
        """Cost of a policy from x0, and the magnitude of its terms (their round-off scale)."""
        x, J, size = x0.copy(), 0.0, 0.0
        for t in range(N):
            u = policy(t, x)
            J += x @ Q @ x + u @ R @ u
            size += nq * (x @ x) + nr * (u @ u)
            x = A @ x + B @ u
        return J + x @ Q_N @ x, size + nqn * (x @ x)

    J, size = rollout(lambda t, x: sol.K[t] @ x)
    assert abs(J - float(x0 @ sol.P[0] @ x0)) <= 1e-6 * J + 1e-10 * size
    assert J <= rollout(lambda t, x: np.zeros(m))[0] * (1 + 1e-9) + 1e-10 * size
    if K_ref is not None:
        assert J <= rollout(lambda t, x: K_ref @ x)[0] * (1 + 1e-9) + 1e-10 * size


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**_PROBLEM)
def test_continuous_finite_horizon_never_nan_and_stays_at_the_care(seed, n, m, log_q, log_r,
                                                                   rotate):
    A, B, Q, R, x0 = random_lq(seed, n, m, log_q, log_r, rotate, continuous=True)
    P_inf = scipy.linalg.solve_continuous_are(A, B, Q, R)
    sol = continuous_finite_lqr(A, B, Q, R, 0.5 * (P_inf + P_inf.T), 1.0, num=3)
    assert np.all(np.isfinite(sol.K)) and np.all(np.isfinite(sol.P))
    K_ref = _reference(clqr, A, B, Q, R)
    if K_ref is not None:
        _assert_matches(A, B, Q, R, x0, sol.K[0], K_ref, continuous=True)


# ---------------------------------------------------------------------------------------------
# The iLQR backward pass (gpslab.backward) on scaled problems
# ---------------------------------------------------------------------------------------------
def scaled_lq(seed, T, n, m, log_x, log_u, quu, limits):
    """A random LQ approximation with state weights ~10**log_x and control weights
    ~10**log_u; ``quu`` "psd", "indefinite" (luu with a negative eigenvalue) or "singular"
    (luu = 0 and no terminal cost: Q_uu = 0 at the last step)."""
    rng = np.random.default_rng(seed)
    sx, su = 10.0 ** log_x, 10.0 ** log_u
    Qr, _ = np.linalg.qr(rng.normal(size=(T, n, n)))
    fx = 0.9 * Qr + 0.2 * rng.normal(size=(T, n, n)) / np.sqrt(n)
    fu = rng.normal(size=(T, n, m)) / np.sqrt(n)
    Wx = rng.normal(size=(T, n, n))
    lxx = sx * (Wx @ np.swapaxes(Wx, 1, 2) / n + 0.1 * np.eye(n))
    Wu = rng.normal(size=(T, m, m))
    luu = su * (Wu @ np.swapaxes(Wu, 1, 2) / m + 0.2 * np.eye(m))
    V = rng.normal(size=(n, n))
    vxx = sx * V @ V.T / n
    if quu == "indefinite":
        luu = luu - 1.5 * np.max(np.linalg.eigvalsh(luu), axis=1)[:, None, None] * np.eye(m)
    elif quu == "singular":
        luu, vxx = np.zeros_like(luu), np.zeros_like(vxx)
    if limits == "none":
        low, high = np.full(m, -np.inf), np.full(m, np.inf)
    else:
        low, high = -rng.uniform(0.05, 0.5, m), rng.uniform(0.05, 0.5, m)
    lq = LQApproximation(
        x_ref=rng.normal(size=(T + 1, n)), u_ref=np.zeros((T, m)), fx=fx, fu=fu,
        lx=sx * rng.normal(size=(T, n)), lu=su * rng.normal(size=(T, m)), lxx=lxx, luu=luu,
        lux=np.zeros((T, m, n)), vx=sx * rng.normal(size=n), vxx=vxx)
    return lq, low, high


def model_rollout(lq, K, x0):
    """Cost of the quadratic model's regulator part along ``du = K dx`` from ``dx_0 = x0``
    (1/2 factors, linear terms dropped: the gains K do not depend on them), and the size of
    its terms."""
    dx, J, size = x0.copy(), 0.0, 0.0
    for t in range(lq.horizon):
        du = K[t] @ dx
        J += 0.5 * (dx @ lq.lxx[t] @ dx + du @ lq.luu[t] @ du)
        size += np.linalg.norm(lq.lxx[t], 2) * (dx @ dx) + np.linalg.norm(lq.luu[t], 2) * (du @ du)
        dx = lq.fx[t] @ dx + lq.fu[t] @ du
    return J + 0.5 * dx @ lq.vxx @ dx, size + np.linalg.norm(lq.vxx, 2) * (dx @ dx)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), T=st.integers(1, 12), n=st.integers(1, 4),
       m=st.integers(1, 3), log_x=st.floats(-8, 8), log_u=st.floats(-8, 8),
       quu=st.sampled_from(["psd", "indefinite", "singular"]),
       limits=st.sampled_from(["none", "finite"]), mode=st.sampled_from(["boxqp", "clamp"]),
       log_lam=st.floats(-12, 0))
def test_backward_pass_never_returns_nan(seed, T, n, m, log_x, log_u, quu, limits, mode,
                                         log_lam):
    """Weights 1e-8..1e8, Q_uu positive definite, indefinite or singular, absolute lam
    1e-12..1: the pass repairs Q_uu (finite gains, a predicted decrease) or reports the step."""
    lq, low, high = scaled_lq(seed, T, n, m, log_x, log_u, quu, limits)
    res = backward_pass(lq, 10.0 ** log_lam, low, high, mode=mode)
    if res.fail_t >= 0:  # reported: then the pass stopped at a step of the horizon
        assert 0 <= res.fail_t < T
        return
    assert np.all(np.isfinite(res.K)) and np.all(np.isfinite(res.k))
    assert np.all(np.isfinite(res.dV))
    # k minimises the regularised model, which is positive definite: the first-order change
    # k'Q_u is a decrease (0 when nothing can move)
    assert res.dV[0] <= 0.0
    if mode == "boxqp" and limits == "finite":
        assert np.all(res.k >= low - 1e-9 * (1 + np.abs(low)))
        assert np.all(res.k <= high + 1e-9 * (1 + np.abs(high)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), T=st.integers(1, 12), n=st.integers(1, 4),
       m=st.integers(1, 3), log_x=st.floats(-8, 8), log_u=st.floats(-8, 8))
def test_backward_pass_gains_match_the_riccati_recursion_at_every_scale(seed, T, n, m, log_x,
                                                                       log_u):
    """Convex, no limits, lam negligible against luu: the gains are the LQR gains of
    ``time_varying_lqr`` (thesis convention: Q = lxx / 2, R = luu / 2, Q_N = vxx / 2),
    compared through the model cost of the policies from a random state."""
    lq, low, high = scaled_lq(seed, T, n, m, log_x, log_u, "psd", "none")
    lam = 1e-14 * float(np.min(np.linalg.eigvalsh(lq.luu)))
    res = backward_pass(lq, lam, low, high, mode="clamp")
    assert res.fail_t == -1
    ref = time_varying_lqr(lq.fx, lq.fu, lq.lxx / 2, lq.luu / 2, lq.vxx / 2)
    x0 = np.random.default_rng(seed).normal(size=n)
    J, size = model_rollout(lq, res.K, x0)
    J_ref, size_ref = model_rollout(lq, ref.K, x0)
    slack = 1e-10 * max(size, size_ref)
    assert abs(J - J_ref) <= 1e-8 * J_ref + slack
    assert J_ref == pytest.approx(float(x0 @ ref.P[0] @ x0), rel=1e-6, abs=slack)


def test_backward_pass_refuses_a_regulariser_that_cannot_repair_q_uu():
    lq, low, high = scaled_lq(0, 4, 2, 1, 0.0, 0.0, "singular", "none")
    for lam in (0.0, -1.0, np.nan, np.inf):  # 0 used to raise ZeroDivisionError in the kernel
        for f in (backward_pass, backward_pass_reference):
            with pytest.raises(ValueError, match=r"^lam must be finite and > 0, got"):
                f(lq, lam, low, high, mode="clamp")
    with pytest.raises(TypeError, match=r"^lam must be a number"):
        backward_pass(lq, "abc", low, high)


def test_backward_pass_reports_gains_that_overflow_at_the_first_step():
    """A singular Q_uu, a huge gradient and lam = 1e-300: k = -Q_u / lam overflows at t = 0,
    where no later step sees it; the pass used to return k = -inf with fail_t = -1."""
    lq, low, high = scaled_lq(1, 1, 2, 1, 0.0, 0.0, "singular", "none")
    lq = lq.replace(lu=np.full((1, 1), 1e10))
    for f in (backward_pass, backward_pass_reference):
        with np.errstate(all="ignore"):
            res = f(lq, 1e-300, low, high, mode="clamp")
        assert res.fail_t == 0
    # with an ordinary lam the same singular Q_uu is repaired: finite gains, no failure
    res = backward_pass(lq, 1e-6, low, high, mode="clamp")
    assert res.fail_t == -1 and np.all(np.isfinite(res.k)) and res.k[0, 0] < 0
