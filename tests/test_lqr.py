"""Tests of gpslab.algos.lqr against independent references.

References: scipy's Riccati solvers, python-control, the batch least-squares solution of the
stacked problem, the Hamiltonian matrix exponential, Monte Carlo rollouts and closed-loop
simulation of the thesis pendulum (defined here, not imported from the envs).
"""

from __future__ import annotations

import doctest
import re
import warnings

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from gpslab.algos import lqr
from gpslab.algos.lqr import (
    LinearizationWarning,
    LQRConvergenceError,
    affine_lqr,
    continuous_finite_lqr,
    continuous_infinite_lqr,
    finite_horizon_lqr,
    infinite_horizon_lqr,
    is_detectable,
    is_stabilizable,
    iterative_lq,
    stochastic_lqr,
    time_varying_lqr,
    track_state_lqr,
    track_trajectory_lqr,
    value_iteration_lqr,
)
from gpslab.costs import Cost

# ---------------------------------------------------------------------------------------------
# Fixtures: random systems, the batch reference, the thesis pendulum
# ---------------------------------------------------------------------------------------------


def random_problem(rng: np.random.Generator, n: int, m: int, radius: float = 1.3):
    """Random (A, B, Q, R): A has some unstable modes, Q and R are positive definite."""
    A = rng.normal(size=(n, n))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
    B = rng.normal(size=(n, m))
    M = rng.normal(size=(n, n))
    L = rng.normal(size=(m, m))
    return A, B, M @ M.T / n + 0.1 * np.eye(n), L @ L.T / m + 0.5 * np.eye(m)


def batch_solution(A, B, c, Q, R, Q_N, x0):
    """Minimise the stacked finite-horizon cost directly (least squares in U).

    A (N,n,n), B (N,n,m), c (N,n), Q (N,n,n), R (N,m,m). X = [x_1..x_N] = Sx x0 + Su U + s.
    Returns the optimal U (N, m) and the optimal cost.
    """
    N, n, m = B.shape
    Phi, Gam, gam = np.eye(n), np.zeros((n, N * m)), np.zeros(n)
    Sx, Su, s = [], [], []
    for t in range(N):
        E = np.zeros((m, N * m))
        E[:, t * m:(t + 1) * m] = np.eye(m)
        Phi, Gam, gam = A[t] @ Phi, A[t] @ Gam + B[t] @ E, A[t] @ gam + c[t]
        Sx.append(Phi), Su.append(Gam), s.append(gam)
    Sx, Su, s = np.vstack(Sx), np.vstack(Su), np.concatenate(s)
    Qbar = scipy.linalg.block_diag(*Q[1:], Q_N)
    Rbar = scipy.linalg.block_diag(*R)
    free = Sx @ x0 + s
    H = Su.T @ Qbar @ Su + Rbar
    U = -np.linalg.solve(H, Su.T @ Qbar @ free)
    X = free + Su @ U
    J = X @ Qbar @ X + U @ Rbar @ U + x0 @ Q[0] @ x0
    return U.reshape(N, m), J


def batch_cost_matrix(A, B, Q, R, Q_N):
    """The matrix P of the optimal cost ``J*(x0) = x0^T P x0`` of the stacked problem, by
    polarisation of :func:`batch_solution`'s optimal costs at e_i and e_i + e_j."""
    N, n, _ = A.shape
    c = np.zeros((N, n))

    def J(x0):
        return batch_solution(A, B, c, Q, R, Q_N, x0)[1]

    E = np.eye(n)
    d = np.array([J(E[i]) for i in range(n)])
    P = np.diag(d)
    for i in range(n):
        for j in range(i + 1, n):
            P[i, j] = P[j, i] = 0.5 * (J(E[i] + E[j]) - d[i] - d[j])
    return P


def simulate_cost(A, B, Q, R, Q_N, K, x0, k=None, c=None):
    """Roll out u_t = K_t x_t (+ k_t) on x' = A_t x + B_t u (+ c_t); return U and the cost."""
    N = K.shape[0]
    x, J, U = x0, 0.0, []
    for t in range(N):
        u = K[t] @ x + (0.0 if k is None else k[t])
        J += x @ Q[t] @ x + u @ R[t] @ u
        x = A[t] @ x + B[t] @ u + (0.0 if c is None else c[t])
        U.append(u)
    return np.array(U), J + x @ Q_N @ x


def rep(M, N):
    return np.broadcast_to(M, (N, *np.shape(M)))


G, DT = 9.81, 0.01  # thesis pendulum: m = l = 1, b = 0


def pendulum_step(x, u):
    """Semi-implicit Euler: theta-dot first, then theta. x (B, 2) = [theta, theta_dot]."""
    th, thd = x[:, 0], x[:, 1]
    thd_next = thd + DT * (u[:, 0] - G * np.sin(th))
    return np.stack([th + DT * thd_next, thd_next], axis=1)


def pendulum_diff(a, b):
    d = np.array(a - b, dtype=float)
    d[..., 0] = (d[..., 0] + np.pi) % (2 * np.pi) - np.pi
    return d


class PendulumSim:
    """The two methods of the gpslab Simulator protocol that the LQR trackers use."""

    step_state = staticmethod(pendulum_step)
    state_difference = staticmethod(pendulum_diff)


UPRIGHT = np.array([np.pi, 0.0])


# ---------------------------------------------------------------------------------------------
# Infinite horizon against scipy / python-control
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed,n,m", [(0, 2, 1), (1, 3, 2), (2, 4, 1), (3, 5, 3), (4, 1, 1)])
def test_discrete_infinite_matches_scipy(seed, n, m):
    A, B, Q, R = random_problem(np.random.default_rng(seed), n, m)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_ref = -np.linalg.solve(R + B.T @ P_ref @ B, B.T @ P_ref @ A)
    for sol in (infinite_horizon_lqr(A, B, Q, R), value_iteration_lqr(A, B, Q, R)):
        assert np.linalg.norm(sol.P - P_ref) / np.linalg.norm(P_ref) < 1e-8
        assert np.linalg.norm(sol.K - K_ref) / np.linalg.norm(K_ref) < 1e-8
    vi = value_iteration_lqr(A, B, Q, R)
    assert vi.n_iter > 1


@pytest.mark.parametrize("seed,n,m", [(10, 2, 1), (11, 3, 2), (12, 4, 1), (13, 5, 3)])
def test_continuous_infinite_matches_scipy(seed, n, m):
    A, B, Q, R = random_problem(np.random.default_rng(seed), n, m)
    P_ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
    sol = continuous_infinite_lqr(A, B, Q, R)
    assert np.linalg.norm(sol.P - P_ref) / np.linalg.norm(P_ref) < 1e-8
    assert np.max(np.linalg.eigvals(A + B @ sol.K).real) < 0


def test_gains_match_python_control():
    A, B, Q, R = random_problem(np.random.default_rng(7), 3, 2)
    K_ref, _, _ = control.dlqr(A, B, Q, R)  # python-control: u = -K x
    assert np.allclose(infinite_horizon_lqr(A, B, Q, R).K, -K_ref, rtol=1e-8, atol=1e-10)
    assert np.allclose(value_iteration_lqr(A, B, Q, R).K, -K_ref, rtol=1e-8, atol=1e-10)
    K_ref, _, _ = control.lqr(A, B, Q, R)
    assert np.allclose(continuous_infinite_lqr(A, B, Q, R).K, -K_ref, rtol=1e-8, atol=1e-10)


def test_value_iteration_reports_non_convergence():
    A, B, Q, R = random_problem(np.random.default_rng(3), 3, 1)
    with pytest.raises(LQRConvergenceError, match="max_iter=3"):
        value_iteration_lqr(A, B, Q, R, max_iter=3)


def test_value_iteration_from_other_psd_start():
    A, B, Q, R = random_problem(np.random.default_rng(5), 3, 2)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    sol = value_iteration_lqr(A, B, Q, R, P0=np.zeros((3, 3)))
    assert np.allclose(sol.P, P_ref, rtol=1e-8)


def test_stabilisability_and_detectability_checks():
    A = np.diag([2.0, 0.5])
    B_bad, B_ok = np.array([[0.0], [1.0]]), np.array([[1.0], [0.0]])
    Q_bad, Q_ok = np.diag([0.0, 1.0]), np.diag([1.0, 0.0])
    R = np.eye(1)
    assert not is_stabilizable(A, B_bad) and is_stabilizable(A, B_ok)
    assert not is_detectable(Q_bad, A) and is_detectable(Q_ok, A)
    for solve in (infinite_horizon_lqr, value_iteration_lqr):
        with pytest.raises(ValueError, match="not stabilisable"):
            solve(A, B_bad, Q_ok, R)
        with pytest.raises(ValueError, match="not detectable"):
            solve(A, B_ok, Q_bad, R)
    # continuous: the mode at -1 is stable there (unstable test is Re >= 0), 0.5 is not
    Ac = np.diag([0.5, -1.0])
    assert not is_stabilizable(Ac, B_bad, continuous=True)
    assert is_stabilizable(Ac, B_ok, continuous=True)
    with pytest.raises(ValueError, match="not stabilisable"):
        continuous_infinite_lqr(Ac, B_bad, np.eye(2), R)
    with pytest.raises(ValueError, match="not detectable"):
        continuous_infinite_lqr(Ac, B_ok, Q_bad, R)
    # discrete marginal mode on the unit circle (|lambda| = 1) must be controllable too
    assert not is_stabilizable(np.diag([0.5, -1.0]), B_ok)


# ---------------------------------------------------------------------------------------------
# Finite horizon, discrete
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed,n,m,N", [(20, 2, 1, 1), (21, 3, 2, 10), (22, 4, 2, 25)])
def test_finite_horizon_matches_batch_least_squares(seed, n, m, N):
    rng = np.random.default_rng(seed)
    A, B, Q, R = random_problem(rng, n, m)
    Q_N = 3.0 * Q
    x0 = rng.normal(size=n)
    sol = finite_horizon_lqr(A, B, Q, R, Q_N, N)
    assert sol.K.shape == (N, m, n) and sol.P.shape == (N + 1, n, n)
    assert np.array_equal(sol.P[N], Q_N)
    U_ref, J_ref = batch_solution(rep(A, N), rep(B, N), np.zeros((N, n)), rep(Q, N), rep(R, N),
                                  Q_N, x0)
    U, J = simulate_cost(rep(A, N), rep(B, N), rep(Q, N), rep(R, N), Q_N, sol.K, x0)
    assert np.allclose(U, U_ref, rtol=1e-8, atol=1e-10)
    assert J == pytest.approx(J_ref, rel=1e-9)
    assert x0 @ sol.P[0] @ x0 == pytest.approx(J_ref, rel=1e-9)


def test_finite_converges_to_infinite_as_horizon_grows():
    A, B, Q, R = random_problem(np.random.default_rng(30), 3, 2)
    P_inf = scipy.linalg.solve_discrete_are(A, B, Q, R)
    errs = [np.linalg.norm(finite_horizon_lqr(A, B, Q, R, np.zeros((3, 3)), N).P[0] - P_inf)
            for N in (2, 10, 400)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] / np.linalg.norm(P_inf) < 1e-10


# ---------------------------------------------------------------------------------------------
# Finite horizon, continuous
# ---------------------------------------------------------------------------------------------
def test_continuous_finite_matches_hamiltonian_exponential():
    """P(t) = Lambda X^-1 with [X; Lambda](t) = expm(-H (T - t)) [I; Q_f] (costate Lambda = P x)."""
    A, B, Q, R = random_problem(np.random.default_rng(40), 3, 2)
    Q_f = np.diag([2.0, 0.0, 1.0])
    T = 1.5
    sol = continuous_finite_lqr(A, B, Q, R, Q_f, T, num=7)
    n = 3
    Ham = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    assert np.allclose(sol.t, np.linspace(0, T, 7))
    for t, P, K in zip(sol.t, sol.P, sol.K, strict=True):
        XL = scipy.linalg.expm(-Ham * (T - t)) @ np.vstack([np.eye(n), Q_f])
        P_ref = XL[n:] @ np.linalg.inv(XL[:n])
        assert np.allclose(P, P_ref, rtol=1e-7, atol=1e-9)
        assert np.allclose(K, -np.linalg.solve(R, B.T @ P_ref), rtol=1e-7, atol=1e-9)
    assert np.allclose(sol.P[-1], Q_f)


def test_continuous_finite_converges_to_care():
    A, B, Q, R = random_problem(np.random.default_rng(41), 3, 1)
    P_inf = scipy.linalg.solve_continuous_are(A, B, Q, R)
    errs = [np.linalg.norm(continuous_finite_lqr(A, B, Q, R, np.zeros((3, 3)), T, num=2).P[0]
                           - P_inf) for T in (0.1, 1.0, 30.0)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] / np.linalg.norm(P_inf) < 1e-7


# ---------------------------------------------------------------------------------------------
# Extensions: stochastic, affine, time-varying
# ---------------------------------------------------------------------------------------------
def test_stochastic_cost_matches_monte_carlo():
    rng = np.random.default_rng(50)
    A, B, Q, R = random_problem(rng, 3, 2, radius=1.1)
    Q_N, N, M = 2.0 * Q, 20, 20_000
    L = rng.normal(size=(3, 3)) * 0.3
    W = L @ L.T
    x0 = np.array([1.0, -0.5, 0.3])
    sol = stochastic_lqr(A, B, Q, R, Q_N, W, N)
    assert np.allclose(sol.K, finite_horizon_lqr(A, B, Q, R, Q_N, N).K)  # certainty equivalence
    assert sol.kappa[N] == 0.0 and sol.kappa.shape == (N + 1,)
    x = np.tile(x0, (M, 1))
    J = np.zeros(M)
    for t in range(N):
        u = x @ sol.K[t].T
        J += np.einsum("bi,ij,bj->b", x, Q, x) + np.einsum("bi,ij,bj->b", u, R, u)
        x = x @ A.T + u @ B.T + rng.normal(size=(M, 3)) @ L.T
    J += np.einsum("bi,ij,bj->b", x, Q_N, x)
    se = J.std(ddof=1) / np.sqrt(M)
    predicted = x0 @ sol.P[0] @ x0 + sol.kappa[0]
    assert abs(J.mean() - predicted) < 3 * se
    assert abs(J.mean() - x0 @ sol.P[0] @ x0) > 3 * se  # the noise term is really needed


@pytest.mark.parametrize("time_varying", [False, True])
def test_affine_matches_batch(time_varying):
    rng = np.random.default_rng(60 + time_varying)
    n, m, N = 3, 2, 15
    if time_varying:
        probs = [random_problem(rng, n, m) for _ in range(N)]
        A, B, Q, R = (np.stack([p[i] for p in probs]) for i in range(4))
        c = rng.normal(size=(N, n))
        sol = affine_lqr(A, B, c, Q, R, Q[0])
        As, Bs, cs, Qs, Rs = A, B, c, Q, R
    else:
        A, B, Q, R = random_problem(rng, n, m)
        c = rng.normal(size=n)
        sol = affine_lqr(A, B, c, Q, R, Q, N=N)
        As, Bs, cs, Qs, Rs = rep(A, N), rep(B, N), rep(c, N), rep(Q, N), rep(R, N)
    Q_N = Qs[0]
    x0 = rng.normal(size=n)
    U_ref, J_ref = batch_solution(As, Bs, cs, Qs, Rs, Q_N, x0)
    U, J = simulate_cost(As, Bs, Qs, Rs, Q_N, sol.K, x0, k=sol.k, c=cs)
    assert np.allclose(U, U_ref, rtol=1e-8, atol=1e-10)
    assert J == pytest.approx(J_ref, rel=1e-9)
    z0 = np.append(x0, 1.0)
    assert z0 @ sol.P_z[0] @ z0 == pytest.approx(J_ref, rel=1e-9)
    # the augmented gain acts on z = [x; 1]: rolling it out gives the optimal controls too
    x, U_z = x0, []
    for t in range(N):
        U_z.append(sol.K_z[t] @ np.append(x, 1.0))
        x = As[t] @ x + Bs[t] @ U_z[-1] + cs[t]
    assert np.allclose(np.array(U_z), U_ref, rtol=1e-8, atol=1e-10)
    assert np.abs(sol.k).max() > 1e-3  # the offset c really changes the policy


def test_time_varying_matches_batch():
    rng = np.random.default_rng(70)
    n, m, N = 3, 2, 12
    probs = [random_problem(rng, n, m) for _ in range(N)]
    A, B, Q, R = (np.stack([p[i] for p in probs]) for i in range(4))
    Q_N = np.eye(n)
    x0 = rng.normal(size=n)
    sol = time_varying_lqr(A, B, Q, R, Q_N)
    U_ref, J_ref = batch_solution(A, B, np.zeros((N, n)), Q, R, Q_N, x0)
    U, J = simulate_cost(A, B, Q, R, Q_N, sol.K, x0)
    assert np.allclose(U, U_ref, rtol=1e-8, atol=1e-10)
    assert x0 @ sol.P[0] @ x0 == pytest.approx(J_ref, rel=1e-9)
    # a constant sequence reproduces the time-invariant solution, constant weights broadcast
    ti = finite_horizon_lqr(A[0], B[0], Q[0], R[0], Q_N, N)
    tv = time_varying_lqr(rep(A[0], N), rep(B[0], N), Q[0], R[0], Q_N)
    assert np.allclose(ti.K, tv.K) and np.allclose(ti.P, tv.P)


# ---------------------------------------------------------------------------------------------
# The conversion to the iLQR / DDP convention (package docstring, "Conventions")
# ---------------------------------------------------------------------------------------------
def ddp_backward(A, B, H, g, H_N, g_N):
    """The DDP backward pass written out, in the DDP convention (independent of gpslab).

    Stage model ``1/2 dz^T H_t dz + g_t^T dz`` with ``dz = [dx; du]``, terminal
    ``1/2 dx^T H_N dx + g_N^T dx``, dynamics ``dx' = A_t dx + B_t du``. Returns K (N, m, n),
    k (N, m) of ``u = u_ref + k + K (x - x_ref)`` and V_xx (N+1, n, n).
    """
    N, n, m = B.shape
    K, k, Vxx = np.empty((N, m, n)), np.empty((N, m)), np.empty((N + 1, n, n))
    Vx, Vxx[N] = g_N, H_N
    for t in range(N - 1, -1, -1):
        F = np.hstack([A[t], B[t]])
        Qzz, Qz = H[t] + F.T @ Vxx[t + 1] @ F, g[t] + F.T @ Vx
        Qxx, Qux, Quu, Qx, Qu = Qzz[:n, :n], Qzz[n:, :n], Qzz[n:, n:], Qz[:n], Qz[n:]
        K[t], k[t] = -np.linalg.solve(Quu, Qux), -np.linalg.solve(Quu, Qu)
        Vx = Qx + K[t].T @ Quu @ k[t] + K[t].T @ Qu + Qux.T @ k[t]
        V = Qxx + K[t].T @ Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
        Vxx[t] = 0.5 * (V + V.T)
    return K, k, Vxx


def test_ddp_convention_conversion():
    """K_ilqr = K_lqr (same sign), V_xx = 2 P for the thesis cost, k = K x_ref - u_ref."""
    rng = np.random.default_rng(80)
    n, m, N = 3, 2, 12
    probs = [random_problem(rng, n, m) for _ in range(N)]
    A, B, Q, R = (np.stack([p[i] for p in probs]) for i in range(4))
    Q_N = 2.0 * np.eye(n)
    sol = time_varying_lqr(A, B, Q, R, Q_N)
    # DDP works on deviations from a reference: any trajectory of the system
    u_ref = rng.normal(size=(N, m))
    x_ref = [rng.normal(size=n)]
    for t in range(N):
        x_ref.append(A[t] @ x_ref[-1] + B[t] @ u_ref[t])
    x_ref = np.array(x_ref)
    z_ref = np.hstack([x_ref[:-1], u_ref])
    x = rng.normal(size=(N, n))
    # scale 2: 1/2 z^T (2 blkdiag(Q, R)) z is the thesis cost itself; scale 1: half of it
    for scale in (2.0, 1.0):
        H = scale * np.stack([scipy.linalg.block_diag(Q[t], R[t]) for t in range(N)])
        K, k, Vxx = ddp_backward(A, B, H, np.einsum("tij,tj->ti", H, z_ref), scale * Q_N,
                                 scale * Q_N @ x_ref[-1])
        assert np.allclose(K, sol.K, rtol=1e-9, atol=1e-11)  # not -K: both carry the minus
        assert np.allclose(Vxx, scale * sol.P, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(k, np.einsum("tij,tj->ti", sol.K, x_ref[:-1]) - u_ref,
                                   atol=1e-9)
        u_ddp = u_ref + k + np.einsum("tij,tj->ti", K, x - x_ref[:-1])
        np.testing.assert_allclose(u_ddp, np.einsum("tij,tj->ti", sol.K, x), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Nonlinear: state tracking on the pendulum (2.2.4)
# ---------------------------------------------------------------------------------------------
def test_state_tracking_stabilises_upright_pendulum():
    policy = track_state_lqr(pendulum_step, UPRIGHT, [0.0], np.eye(2), np.eye(1),
                             state_difference=pendulum_diff)
    x = np.array([[np.pi + 0.3, 0.0], [np.pi - 0.3, 0.0]])
    for _ in range(int(5.0 / DT)):
        x = pendulum_step(x, policy(x))
    assert np.max(np.abs(pendulum_diff(x, UPRIGHT))) < 1e-3


def test_state_tracking_uses_simulator_state_difference():
    """Through the simulator protocol the angle error wraps: -pi + 0.3 is 0.3 from upright."""
    policy = track_state_lqr(PendulumSim(), UPRIGHT, [0.0], np.eye(2), np.eye(1))
    x = np.array([[-np.pi + 0.3, 0.0]])
    assert np.allclose(policy(x), policy(np.array([[np.pi + 0.3, 0.0]])))
    for _ in range(500):
        x = pendulum_step(x, policy(x))
    assert np.max(np.abs(pendulum_diff(x, UPRIGHT))) < 1e-3


def test_state_tracking_rejects_non_fixed_point():
    with pytest.raises(ValueError, match="not a fixed point"):
        track_state_lqr(pendulum_step, [np.pi / 2, 0.0], [0.0], np.eye(2), np.eye(1))
    # hanging at pi/2 needs u = g sin(pi/2): then it is a fixed point (stabilisable, too)
    track_state_lqr(pendulum_step, [np.pi / 2, 0.0], [G], np.eye(2), np.eye(1))


# ---------------------------------------------------------------------------------------------
# Nonlinear: trajectory tracking (2.2.5)
# ---------------------------------------------------------------------------------------------
def nominal_pendulum(N=300):
    u = (2.0 * np.sin(2 * np.pi * DT * np.arange(N)))[:, None]
    x = np.empty((N + 1, 2))
    x[0] = [0.5, 0.0]
    for t in range(N):
        x[t + 1] = pendulum_step(x[t:t + 1], u[t:t + 1])[0]
    return x, u


def test_tvlqr_tracks_feasible_trajectory():
    xs, us = nominal_pendulum()
    N = len(us)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LinearizationWarning)
        policy = track_trajectory_lqr(pendulum_step, xs, us, np.eye(2), 0.1 * np.eye(1),
                                      10 * np.eye(2), state_difference=pendulum_diff)
    assert policy.K.shape == (N, 1, 2) and np.abs(policy.k).max() < 1e-8
    x = xs[0] + np.array([[0.2, -0.3], [-0.2, 0.3], [0.3, 0.3]])
    x_open = x.copy()
    for t in range(N):
        x = pendulum_step(x, policy(x, t))
        x_open = pendulum_step(x_open, np.repeat(us[t:t + 1], 3, axis=0))
    assert np.max(np.abs(pendulum_diff(x, xs[-1]))) < 0.05
    assert np.max(np.abs(pendulum_diff(x_open, xs[-1]))) > 0.3  # open loop does not recover


def test_tvlqr_infeasible_trajectory_warns_and_still_tracks():
    N = 300
    xs = np.tile([np.pi / 2, 0.0], (N + 1, 1))  # held horizontal with no torque: infeasible
    us = np.zeros((N, 1))
    with pytest.warns(LinearizationWarning, match="infeasible"):
        policy = track_trajectory_lqr(PendulumSim(), xs, us, 100 * np.eye(2), 0.01 * np.eye(1))
    assert np.allclose(policy.defects[:, 1], -DT * G)
    x = xs[:1].copy()
    x_no_ff = x.copy()  # the same gains without the feed-forward from the defect terms
    for t in range(N):
        x = pendulum_step(x, policy(x, t))
        x_no_ff = pendulum_step(x_no_ff, (policy.K[t] @ pendulum_diff(x_no_ff, xs[t])[0])[None])
    err, err_no_ff = abs(x[0, 0] - np.pi / 2), abs(x_no_ff[0, 0] - np.pi / 2)
    assert err < 0.01 and err_no_ff > 10 * err


# ---------------------------------------------------------------------------------------------
# Iterative LQ (2.2.6)
# ---------------------------------------------------------------------------------------------
class QuadraticCost(Cost):
    state_dim, action_dim = 2, 1

    def __init__(self, Q, R, Q_N):
        self.Q, self.R, self.Q_N = Q, R, Q_N

    def running(self, x, u, t):
        return np.einsum("bi,ij,bj->b", x, self.Q, x) + np.einsum("bi,ij,bj->b", u, self.R, u)

    def terminal(self, x):
        return np.einsum("bi,ij,bj->b", x, self.Q_N, x)


class PendulumSwingCost(Cost):
    state_dim, action_dim = 2, 1

    def running(self, x, u, t):
        return DT * (10 * (1 + np.cos(x[:, 0])) + 0.1 * x[:, 1] ** 2 + 0.01 * u[:, 0] ** 2)

    def terminal(self, x):
        return 100 * (1 + np.cos(x[:, 0])) + 10 * x[:, 1] ** 2


def double_integrator():
    dt = 0.1
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[0.5 * dt**2], [dt]])
    return A, B, np.eye(2), np.eye(1), 10 * np.eye(2)


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_iterative_lq_converges_to_lqr_on_linear_quadratic(alpha):
    A, B, Q, R, Q_N = double_integrator()
    N, x0 = 30, np.array([1.0, -0.5])
    cost = QuadraticCost(Q, R, Q_N)

    def step(x, u):
        return x @ A.T + u @ B.T

    res = iterative_lq(step, x0, np.zeros((N, 1)), cost, alpha=alpha, tol=1e-14, max_iter=80)
    U_ref, J_ref = batch_solution(rep(A, N), rep(B, N), np.zeros((N, 2)), rep(Q, N), rep(R, N),
                                  Q_N, x0)
    assert res.converged
    assert np.allclose(res.u, U_ref, atol=1e-6)
    assert res.costs[-1] == pytest.approx(J_ref, rel=1e-9)
    if alpha == 0.0:  # a single LQ step is exact on an LQ problem, with the LQR gains
        assert res.costs[1] == pytest.approx(J_ref, rel=1e-9)
        assert np.allclose(res.K, finite_horizon_lqr(A, B, Q, R, Q_N, N).K, atol=1e-6)
    else:  # the proximity term slows the approach
        assert res.costs[1] > J_ref * (1 + 1e-6) and len(res.costs) > 3


class DoubleWellCost(Cost):
    """Non-convex in x_0 around 0 (lxx = -4 there): the LQ model must be convexified."""

    state_dim, action_dim = 2, 1

    def running(self, x, u, t):
        return (x[:, 0] ** 2 - 1) ** 2 + 0.1 * u[:, 0] ** 2

    def terminal(self, x):
        return 10 * (x[:, 0] ** 2 - 1) ** 2 + x[:, 1] ** 2


def test_iterative_lq_convexifies_nonconvex_cost():
    A, B, *_ = double_integrator()

    def step(x, u):
        return x @ A.T + u @ B.T

    # started on the hump of the double well; the raw LQ model there is a saddle
    res = iterative_lq(step, [0.01, 0.0], np.zeros((30, 1)), DoubleWellCost(), alpha=0.0,
                       max_iter=30)
    assert np.all(np.isfinite(res.costs)) and np.all(np.isfinite(res.x))
    assert res.costs[-1] < 0.5 * res.costs[0]
    assert abs(abs(res.x[-1, 0]) - 1.0) < 0.2  # it reached one of the wells


def _thesis_iterative_lq_step(step, diff, x, u, cost, alpha, min_eig=1e-6):
    """One step of 2.2.6 in the thesis's own form, written out here: the model
    ``z^T M z + 2 g^T z`` (no 1/2) of ``(1 - alpha) J + alpha (|dx|^2 + |du|^2)``, convexified
    to eigenvalues >= min_eig, solved by the Riccati recursion on ``[dx; 1]`` with the cross
    term ``S`` and the linear terms. Returns K (N, m, n), k (N, m)."""
    N, n, m = u.shape[0], x.shape[1], u.shape[1]
    eps = 1e-5
    J = np.empty((N, n, n + m))
    for j in range(n + m):  # central differences, one coordinate at a time
        e = np.zeros(n + m)
        e[j] = eps
        fp = step(x[:-1] + e[:n], u + e[n:])
        fm = step(x[:-1] - e[:n], u - e[n:])
        J[:, :, j] = diff(fp, fm) / (2 * eps)
    A, B = J[:, :, :n], J[:, :, n:]
    rd = cost.running_derivatives(x[:-1], u, np.arange(N))
    td = cost.terminal_derivatives(x[-1:])

    def floor(M):
        w = np.linalg.eigvalsh(M)[0]
        return M + max(0.0, min_eig - w) * np.eye(M.shape[0])

    b = 0.5 * (1 - alpha)
    P = np.zeros((n + 1, n + 1))
    P[:n, :n] = floor(b * td.lxx[0] + alpha * np.eye(n))
    P[:n, n] = P[n, :n] = b * td.lx[0]
    K, k = np.empty((N, m, n)), np.empty((N, m))
    for t in range(N - 1, -1, -1):
        H = np.block([[rd.lxx[t], rd.lux[t].T], [rd.lux[t], rd.luu[t]]])
        M = floor(b * H + alpha * np.eye(n + m))
        Qz = np.zeros((n + 1, n + 1))
        Qz[:n, :n] = M[:n, :n]
        Qz[:n, n] = Qz[n, :n] = b * rd.lx[t]
        Sz = np.concatenate([M[n:, :n], b * rd.lu[t][:, None]], axis=1)  # (m, n + 1)
        Az = np.eye(n + 1)
        Az[:n, :n] = A[t]
        Bz = np.zeros((n + 1, m))
        Bz[:n] = B[t]
        R = M[n:, n:]
        Kz = -np.linalg.solve(R + Bz.T @ P @ Bz, Bz.T @ P @ Az + Sz)
        P = Qz + Az.T @ P @ Az + (Bz.T @ P @ Az + Sz).T @ Kz
        P = 0.5 * (P + P.T)
        K[t], k[t] = Kz[:, :n], Kz[:, n]
    return K, k


@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_iterative_lq_step_equals_the_thesis_form_solve(alpha):
    """iterative_lq solves each LQ problem with the shared backward pass (1/2 factors): one
    step gives the gains and the trajectory of the thesis's own form of 2.2.6, to rounding."""
    N, x0 = 60, np.array([np.pi / 2, 0.3])
    cost = PendulumSwingCost()
    u0 = np.sin(0.1 * np.arange(N))[:, None]
    x = np.empty((N + 1, 2))
    x[0] = x0
    for t in range(N):
        x[t + 1] = pendulum_step(x[t:t + 1], u0[t:t + 1])[0]
    res = iterative_lq(PendulumSim(), x0, u0, cost, alpha=alpha, max_iter=1)
    K, k = _thesis_iterative_lq_step(pendulum_step, pendulum_diff, x, u0, cost, alpha)
    np.testing.assert_allclose(res.K, K, rtol=1e-9, atol=1e-9 * np.max(np.abs(K)))
    xs = np.empty_like(x)
    xs[0] = x0
    us = np.empty_like(u0)
    for t in range(N):
        us[t] = u0[t] + k[t] + K[t] @ pendulum_diff(xs[t], x[t])
        xs[t + 1] = pendulum_step(xs[t:t + 1], us[t:t + 1])[0]
    np.testing.assert_allclose(res.u, us, rtol=1e-9, atol=1e-9)
    assert res.costs[1] == pytest.approx(float(cost.total(xs, us)), rel=1e-12)
    assert res.costs[1] < res.costs[0]


def test_iterative_lq_rejects_non_cost():
    with pytest.raises(TypeError, match="cost"):
        iterative_lq(pendulum_step, [0.0, 0.0], np.zeros((5, 1)), object())


def test_iterative_lq_decreases_pendulum_cost():
    N = 150
    res = iterative_lq(PendulumSim(), [np.pi / 2, 0.0], np.zeros((N, 1)), PendulumSwingCost(),
                       alpha=0.3, max_iter=25)
    assert res.x.shape == (N + 1, 2) and res.u.shape == (N, 1) and res.K.shape == (N, 1, 2)
    assert res.costs[-1] < 0.2 * res.costs[0]
    # the returned trajectory is the rollout of the returned controls
    x = np.empty_like(res.x)
    x[0] = [np.pi / 2, 0.0]
    for t in range(N):
        x[t + 1] = pendulum_step(x[t:t + 1], res.u[t:t + 1])[0]
    assert np.allclose(x, res.x)
    assert res.costs[-1] == pytest.approx(PendulumSwingCost().total(x, res.u))


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------
_A, _B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [1.0]])  # stabilisable
_Q, _R = np.eye(2), np.eye(1)
_NAN = np.array([[1.0, np.nan], [0.0, 1.0]])
_NONSYM = np.array([[1.0, 0.5], [0.0, 1.0]])
_INDEF = np.diag([1.0, -1.0])
_step_ok = pendulum_step

BAD_INPUTS = {
    "A wrong shape": (lambda: finite_horizon_lqr(np.ones((2, 3)), _B, _Q, _R, _Q, 5), "A"),
    "B wrong rows": (lambda: finite_horizon_lqr(_A, np.ones((3, 1)), _Q, _R, _Q, 5), "B"),
    "A NaN": (lambda: finite_horizon_lqr(_NAN, _B, _Q, _R, _Q, 5), "A"),
    "B inf": (lambda: infinite_horizon_lqr(_A, np.array([[np.inf], [1.0]]), _Q, _R), "B"),
    "Q not symmetric": (lambda: finite_horizon_lqr(_A, _B, _NONSYM, _R, _Q, 5), "Q"),
    "Q_N indefinite": (lambda: finite_horizon_lqr(_A, _B, _Q, _R, _INDEF, 5), "Q_N"),
    "R not PD": (lambda: finite_horizon_lqr(_A, _B, _Q, np.zeros((1, 1)), _Q, 5), "R"),
    "R wrong shape": (lambda: infinite_horizon_lqr(_A, _B, _Q, np.eye(2)), "R"),
    "horizon 0": (lambda: finite_horizon_lqr(_A, _B, _Q, _R, _Q, 0), "N"),
    "horizon fractional": (lambda: finite_horizon_lqr(_A, _B, _Q, _R, _Q, 2.5), "N"),
    "VI Q indefinite": (lambda: value_iteration_lqr(_A, _B, _INDEF, _R), "Q"),
    "VI P0 indefinite": (lambda: value_iteration_lqr(_A, _B, _Q, _R, P0=_INDEF), "P0"),
    "CARE R not PD": (lambda: continuous_infinite_lqr(_A, _B, _Q, -np.eye(1)), "R"),
    "continuous T 0": (lambda: continuous_finite_lqr(_A, _B, _Q, _R, _Q, 0.0), "T"),
    "continuous Q_f": (lambda: continuous_finite_lqr(_A, _B, _Q, _R, _INDEF, 1.0), "Q_f"),
    "continuous t_eval": (lambda: continuous_finite_lqr(_A, _B, _Q, _R, _Q, 1.0,
                                                        t_eval=[0.0, 2.0]), "t_eval"),
    "stochastic W": (lambda: stochastic_lqr(_A, _B, _Q, _R, _Q, _INDEF, 5), "W"),
    "stochastic horizon": (lambda: stochastic_lqr(_A, _B, _Q, _R, _Q, _Q, 0), "N"),
    "LTV B length": (lambda: time_varying_lqr(rep(_A, 4), rep(_B, 3), _Q, _R, _Q), "B"),
    "LTV R length": (lambda: time_varying_lqr(rep(_A, 4), rep(_B, 4), _Q, rep(_R, 3), _Q), "R"),
    "LTV A 2-D": (lambda: time_varying_lqr(_A, _B, _Q, _R, _Q), "A"),
    "LTV Q_t not symmetric": (lambda: time_varying_lqr(rep(_A, 4), rep(_B, 4), rep(_NONSYM, 4),
                                                       _R, _Q), "Q"),
    "affine c shape": (lambda: affine_lqr(_A, _B, np.ones(3), _Q, _R, _Q, N=5), "c"),
    "affine no N": (lambda: affine_lqr(_A, _B, np.ones(2), _Q, _R, _Q), "N"),
    "affine horizon 0": (lambda: affine_lqr(_A, _B, np.ones(2), _Q, _R, _Q, N=0), "N"),
    "track x_star NaN": (lambda: track_state_lqr(_step_ok, [np.nan, 0.0], [0.0], _Q, _R),
                         "x_star"),
    "track Q shape": (lambda: track_state_lqr(_step_ok, UPRIGHT, [0.0], np.eye(3), _R), "Q"),
    "track R not PD": (lambda: track_state_lqr(_step_ok, UPRIGHT, [0.0], _Q, 0 * _R), "R"),
    "tvlqr u_star length": (lambda: track_trajectory_lqr(_step_ok, np.zeros((5, 2)),
                                                         np.zeros((3, 1)), _Q, _R), "u_star"),
    "tvlqr one state": (lambda: track_trajectory_lqr(_step_ok, np.zeros((1, 2)),
                                                     np.zeros((0, 1)), _Q, _R), "len(x_star)"),
    "tvlqr Q_N indefinite": (lambda: track_trajectory_lqr(_step_ok, np.zeros((3, 2)),
                                                          np.zeros((2, 1)), _Q, _R, _INDEF),
                             "Q_N"),
    "ilq alpha 1": (lambda: iterative_lq(_step_ok, [0.0, 0.0], np.zeros((5, 1)),
                                         PendulumSwingCost(), alpha=1.0), "alpha"),
    "ilq empty controls": (lambda: iterative_lq(_step_ok, [0.0, 0.0], np.zeros((0, 1)),
                                                PendulumSwingCost()), "len(u_init)"),
    "ilq x0 NaN": (lambda: iterative_lq(_step_ok, [np.nan, 0.0], np.zeros((5, 1)),
                                        PendulumSwingCost()), "x0"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS), ids=list(BAD_INPUTS))
def test_bad_input_raises_value_error_naming_argument(case):
    call, name = BAD_INPUTS[case]
    with pytest.raises(ValueError, match=rf"^{re.escape(name)}(?![\w(])"):
        call()


def test_dynamics_of_wrong_type_or_shape():
    with pytest.raises(TypeError, match="dynamics"):
        track_state_lqr(42, UPRIGHT, [0.0], _Q, _R)
    with pytest.raises(ValueError, match="dynamics returned shape"):
        track_state_lqr(lambda x, u: x[:, :1], UPRIGHT, [0.0], _Q, _R)


def test_policies_check_their_arguments():
    policy = track_state_lqr(pendulum_step, UPRIGHT, [0.0], _Q, _R)
    with pytest.raises(ValueError, match="^x "):
        policy(np.zeros(3))
    xs, us = nominal_pendulum(20)
    tv = track_trajectory_lqr(pendulum_step, xs, us, _Q, _R)
    with pytest.raises(ValueError, match="^t "):
        tv(xs[0], 20)
    u_batch = tv(np.stack([xs[3], xs[3]]), np.array([3, 3]))
    assert u_batch.shape == (2, 1) and np.allclose(u_batch, us[3], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Properties over random sizes
# ---------------------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 4), m=st.integers(1, 4), N=st.integers(1, 30),
       seed=st.integers(0, 2**32 - 1))
def test_finite_horizon_properties(n, m, N, seed):
    rng = np.random.default_rng(seed)
    A, B, Q, R = random_problem(rng, n, m)
    Q_N = Q * rng.uniform(0, 3)
    sol = finite_horizon_lqr(A, B, Q, R, Q_N, N)
    # the whole matrix P[0] is the batch optimum's quadratic form (not only along one x0)
    P_ref = batch_cost_matrix(rep(A, N), rep(B, N), rep(Q, N), rep(R, N), Q_N)
    assert np.allclose(sol.P[0], P_ref, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(P_ref).max()))
    scale = np.abs(sol.P).max(axis=(1, 2))
    assert np.all(np.linalg.eigvalsh(sol.P)[:, 0] >= -1e-10 * scale)
    x0 = rng.normal(size=n)
    _, J = simulate_cost(rep(A, N), rep(B, N), rep(Q, N), rep(R, N), Q_N, sol.K, x0)
    assert J == pytest.approx(x0 @ sol.P[0] @ x0, rel=1e-8, abs=1e-10)
    # optimality: perturbing the first control can only cost more
    U_opt, _ = simulate_cost(rep(A, N), rep(B, N), rep(Q, N), rep(R, N), Q_N, sol.K, x0)
    du = rng.normal(size=m) * 1e-2
    x1 = A @ x0 + B @ (U_opt[0] + du)
    J_pert = x0 @ Q @ x0 + (U_opt[0] + du) @ R @ (U_opt[0] + du) + x1 @ sol.P[1] @ x1
    assert J_pert >= J - 1e-10 * max(1.0, abs(J))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 4), m=st.integers(1, 4), seed=st.integers(0, 2**32 - 1))
def test_infinite_horizon_properties(n, m, seed):
    A, B, Q, R = random_problem(np.random.default_rng(seed), n, m)
    for sol in (value_iteration_lqr(A, B, Q, R), infinite_horizon_lqr(A, B, Q, R)):
        P = sol.P
        residual = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) \
            + Q - P
        assert np.abs(residual).max() <= 1e-8 * max(1.0, np.abs(P).max())
        Acl = A + B @ sol.K
        assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1.0
        # P is the infinite-horizon cost of the closed loop u = K x, computed independently
        P_K = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q + sol.K.T @ R @ sol.K)
        assert np.allclose(P, P_K, rtol=1e-7, atol=1e-9 * np.abs(P_K).max())
        assert np.linalg.eigvalsh(P)[0] > 0


def test_module_docstring_example_runs():
    result = doctest.testmod(lqr, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
