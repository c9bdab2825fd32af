"""The iLQR / DDP backward pass (gpslab.backward).

- The compiled kernel (``backward_pass``) equals the numpy reference
  (``backward_pass_reference``) to 1e-10 on seeded random problems: m = 1 and m > 1, PSD and
  indefinite Q_uu, no / finite / mixed (one-sided, partly infinite) limits with controls
  clamped, "boxqp" and "clamp", with and without the DDP terms and a dynamics defect fc,
  with a warm start (K, k, dV, Q_uu, fail_t, n_clamped).
- Independent references for the reference itself: the brute-force (stacked least-squares)
  solution of the whole finite-horizon LQ problem and of every tail problem (also with a
  defect fc), the Riccati recursion of ``finite_horizon_lqr`` with its documented convention,
  hand-computed one-step problems, a forward evaluation of
  the quadratic model (the predicted change dV is exact at alpha = 1 for whatever gains the
  pass returns), scipy's L-BFGS-B for the box QP.
- Non-finite data stops the pass at the step where Q first becomes non-finite.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from gpslab import _lq_kernels
from gpslab.algos.lqr import finite_horizon_lqr
from gpslab.backward import backward_pass, backward_pass_reference, box_qp_reference
from gpslab.lq import LQApproximation

# ------------------------------------------------------------------------------ problems ----


def _sym(M):
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def random_lq(rng, T, n, m, *, quu="psd", second_order=False, limits="none", fc=False):
    """A random LQ approximation and control limits (low, high) (m,).

    quu: "psd" (luu positive definite, the whole stage cost convex) or "indefinite" (luu
    with negative eigenvalues, so Q_uu is indefinite at some steps and the regulariser acts).
    limits: "none" (infinite), "finite" (tight boxes, controls clamp) or "mixed" (per control
    infinite, one-sided or two-sided).
    """
    # a rotation shrunk a little plus noise: |fx| ~ 1, so V neither vanishes nor explodes
    Qr, _ = np.linalg.qr(rng.normal(size=(T, n, n)))
    fx = 0.9 * Qr + 0.2 * rng.normal(size=(T, n, n)) / np.sqrt(n)
    fu = rng.normal(size=(T, n, m)) / np.sqrt(n)
    lx = rng.normal(size=(T, n))
    lu = 3.0 * rng.normal(size=(T, m))
    # a convex joint stage cost [[lxx, lux'], [lux, luu]] (PSD by construction)
    W = rng.normal(size=(T, n + m, n + m))
    joint = W @ np.swapaxes(W, 1, 2) / (n + m)
    joint[:, n:, n:] += 0.2 * np.eye(m)
    lxx, luu, lux = joint[:, :n, :n].copy(), joint[:, n:, n:].copy(), joint[:, n:, :n].copy()
    if quu == "indefinite":  # eigenvalues in [-0.5, 1], one of them at -0.5
        Qm, _ = np.linalg.qr(rng.normal(size=(T, m, m)))
        w = rng.uniform(-0.5, 1.0, (T, m))
        w[:, 0] = -0.5
        luu = (Qm * w[:, None, :]) @ np.swapaxes(Qm, 1, 2)
    V = rng.normal(size=(n, n))
    vxx = V @ V.T / n
    vx = rng.normal(size=n)
    if limits == "none":
        low, high = np.full(m, -np.inf), np.full(m, np.inf)
    elif limits == "finite":
        low, high = -rng.uniform(0.05, 0.5, m), rng.uniform(0.05, 0.5, m)
    elif limits == "mixed":
        low, high = -rng.uniform(0.05, 0.5, m), rng.uniform(0.05, 0.5, m)
        kind = rng.integers(0, 4, m)
        kind[0] = 1  # at least one one-sided limit
        low[kind == 1] = -np.inf
        high[kind == 2] = np.inf
        low[kind == 3], high[kind == 3] = -np.inf, np.inf
    else:
        raise ValueError(limits)
    lo_f = np.where(np.isfinite(low), low, -1.0)
    hi_f = np.where(np.isfinite(high), high, 1.0)
    u_ref = lo_f + (hi_f - lo_f) * rng.uniform(0.1, 0.9, (T, m))  # inside the limits
    x_ref = rng.normal(size=(T + 1, n))
    extra = {}
    if second_order:
        extra = dict(fxx=0.03 * _sym(rng.normal(size=(T, n, n, n))),
                     fuu=0.03 * _sym(rng.normal(size=(T, n, m, m))),
                     fux=0.03 * rng.normal(size=(T, n, m, n)))
    if fc:
        extra["fc"] = rng.normal(size=(T, n))
    lq = LQApproximation(x_ref=x_ref, u_ref=u_ref, fx=fx, fu=fu, lx=lx, lu=lu, lxx=lxx,
                         luu=luu, lux=lux, vx=vx, vxx=vxx, **extra)
    return lq, low, high


# ------------------------------------------------------ independent references (brute force) --


def stacked_tail(lq: LQApproximation, s: int, fc=None):
    """The LQ problem from step s as a quadratic in the stacked du_s..du_{T-1}, built directly
    from its definition (dx_{t+1} = fx dx + fu du (+ fc); stage cost with 1/2 factors).

    Returns (H, h, G): the model cost change is ``1/2 U'HU + (h + G dx_s)'U + const(dx_s)``,
    so the optimal ``U*(dx_s) = -H^{-1} (h + G dx_s)``.
    """
    T, n, m = lq.horizon, lq.state_dim, lq.action_dim
    N = T - s
    nx, nu = (N + 1) * n, N * m
    # z = [dx_s, ..., dx_T, du_s, ..., du_{T-1}] = Mu U + Mx dx_s + c
    Mu = np.zeros((nx + nu, nu))
    Mx = np.zeros((nx + nu, n))
    c = np.zeros(nx + nu)
    Mx[:n] = np.eye(n)
    Mu[nx:] = np.eye(nu)
    for j in range(N):
        t = s + j
        r, rn = slice(j * n, (j + 1) * n), slice((j + 1) * n, (j + 2) * n)
        Mx[rn] = lq.fx[t] @ Mx[r]
        Mu[rn] = lq.fx[t] @ Mu[r]
        Mu[rn, j * m:(j + 1) * m] += lq.fu[t]
        c[rn] = lq.fx[t] @ c[r] + (0.0 if fc is None else fc[t])
    Wz = np.zeros((nx + nu, nx + nu))
    g = np.zeros(nx + nu)
    for j in range(N):
        t = s + j
        xs, us = slice(j * n, (j + 1) * n), slice(nx + j * m, nx + (j + 1) * m)
        Wz[xs, xs] = lq.lxx[t]
        Wz[us, us] = lq.luu[t]
        Wz[us, xs] = lq.lux[t]
        Wz[xs, us] = lq.lux[t].T
        g[xs], g[us] = lq.lx[t], lq.lu[t]
    Wz[N * n:nx, N * n:nx] = lq.vxx
    g[N * n:nx] = lq.vx
    H = Mu.T @ Wz @ Mu
    h = Mu.T @ (Wz @ c + g)
    G = Mu.T @ Wz @ Mx
    return H, h, G


def model_cost(lq: LQApproximation, du: np.ndarray, dx0=None):
    """Cost of the quadratic model (minus its value at the reference) along du (T, m)."""
    T, n = lq.horizon, lq.state_dim
    dx = np.zeros(n) if dx0 is None else dx0
    J = 0.0
    for t in range(T):
        J += (lq.lx[t] @ dx + lq.lu[t] @ du[t] + 0.5 * dx @ lq.lxx[t] @ dx
              + 0.5 * du[t] @ lq.luu[t] @ du[t] + du[t] @ lq.lux[t] @ dx)
        dx = lq.fx[t] @ dx + lq.fu[t] @ du[t]
    return J + lq.vx @ dx + 0.5 * dx @ lq.vxx @ dx


def closed_loop_du(lq, K, k, alpha=1.0):
    """du_t = alpha k_t + K_t dx_t along the linear model from dx_0 = 0."""
    dx = np.zeros(lq.state_dim)
    du = np.zeros_like(k)
    for t in range(lq.horizon):
        du[t] = alpha * k[t] + K[t] @ dx
        dx = lq.fx[t] @ dx + lq.fu[t] @ du[t]
    return du


# --------------------------------------------------------------- kernel == reference ----

CASES = [(m, quu, limits, mode, second)
         for m in (1, 3)
         for quu in ("psd", "indefinite")
         for limits in ("none", "finite", "mixed")
         for mode in ("boxqp", "clamp")
         for second in (False, True)]


def _lam(rng, quu, second_order=False):
    """A regulariser: any size for convex problems; where Q_uu may have negative curvature
    (indefinite luu, or DDP terms) at least 2, so that k and V stay moderate (with a tiny lam
    there, -Q_u / lam and the negative curvature it feeds into V_xx grow without bound)."""
    convex = quu == "psd" and not second_order
    return float(10.0 ** rng.uniform(-3, 0) if convex else rng.uniform(2.0, 5.0))


def _close(a, b, tol=1e-10):
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    np.testing.assert_allclose(a, b, rtol=tol, atol=tol * scale)


@pytest.mark.parametrize("m,quu,limits,mode,second", CASES)
def test_kernel_equals_reference(m, quu, limits, mode, second):
    seed = CASES.index((m, quu, limits, mode, second))
    rng = np.random.default_rng(1000 + seed)
    clamped = 0
    for rep in range(3):
        T, n = int(rng.integers(1, 7)), int(rng.integers(1, 5))
        lq, low, high = random_lq(rng, T, n, m, quu=quu, second_order=second, limits=limits)
        lam = _lam(rng, quu, second)
        k_warm = None if rep == 0 else rng.normal(size=(T, m))
        got = backward_pass(lq, lam, low, high, mode=mode, k_warm=k_warm)
        ref = backward_pass_reference(lq, lam, low, high, mode=mode, k_warm=k_warm)
        assert got.fail_t == ref.fail_t == -1
        assert got.n_clamped == ref.n_clamped
        _close(got.K, ref.K)
        _close(got.k, ref.k)
        _close(got.dV, ref.dV)
        _close(got.Quu, ref.Quu)
        assert got.K.shape == (T, m, n) and got.k.shape == (T, m) and got.dV.shape == (2,)
        clamped += got.n_clamped
        if mode == "boxqp":  # the step keeps the controls inside the limits
            u = lq.u_ref + got.k
            assert np.all(u >= low - 1e-12) and np.all(u <= high + 1e-12)
        else:
            assert got.n_clamped == 0
    if mode == "boxqp" and limits == "finite":
        assert clamped > 0  # the limits were active: the clamped branch was exercised


@pytest.mark.parametrize("second,fc", [(False, True), (True, False)])
def test_kernel_blas_path_equals_reference_and_the_loops(second, fc):
    """From ``BLAS_MIN_STATE`` states on the pass multiplies through BLAS: equal to the
    reference (box limits active, affine defect, second-order terms) and to the loops it
    replaces there, which small systems keep."""
    from gpslab._lq_kernels import BLAS_MIN_STATE

    rng = np.random.default_rng(31)
    n = BLAS_MIN_STATE + 8
    lq, low, high = random_lq(rng, 6, n, 3, quu="psd", second_order=second, limits="finite",
                              fc=fc)
    ref = backward_pass_reference(lq, 1e-3, low, high, mode="boxqp")
    blas = backward_pass(lq, 1e-3, low, high, mode="boxqp")
    loops = backward_pass(lq, 1e-3, low, high, mode="boxqp", blas_min_state=10**9)
    assert blas.fail_t == loops.fail_t == ref.fail_t == -1
    assert blas.n_clamped == loops.n_clamped == ref.n_clamped > 0
    for got in (blas, loops):
        for a, b in ((got.K, ref.K), (got.k, ref.k), (got.dV, ref.dV), (got.Quu, ref.Quu)):
            _close(a, b)
    assert not np.array_equal(blas.K, loops.K)  # two summation orders: the BLAS path ran


def test_kernel_equals_reference_many_seeds():
    """A wider sweep (random T, n, m, problem kind, limits and mode per seed)."""
    rng = np.random.default_rng(7)
    n_clamped = 0
    for _ in range(60):
        T, n, m = int(rng.integers(1, 9)), int(rng.integers(1, 6)), int(rng.integers(1, 5))
        quu, second = ("psd", "indefinite")[rng.integers(2)], bool(rng.integers(2))
        lq, low, high = random_lq(rng, T, n, m, quu=quu, second_order=second,
                                  limits=("none", "finite", "mixed")[rng.integers(3)],
                                  fc=bool(rng.integers(2)))
        lam = _lam(rng, quu, second)
        mode = ("boxqp", "clamp")[rng.integers(2)]
        got = backward_pass(lq, lam, low, high, mode=mode)
        ref = backward_pass_reference(lq, lam, low, high, mode=mode)
        assert (got.fail_t, got.n_clamped) == (ref.fail_t, ref.n_clamped)
        _close(got.K, ref.K)
        _close(got.k, ref.k)
        _close(got.dV, ref.dV)
        _close(got.Quu, ref.Quu)
        n_clamped += got.n_clamped
    assert n_clamped > 10


def test_limits_and_warm_start_of_any_array_kind_give_the_same_pass():
    """Lists, integer arrays and strided views of the limits and warm start are converted at
    the boundary: the same gains, bit for bit."""
    rng = np.random.default_rng(11)
    T, n, m = 5, 3, 2
    lq, _, _ = random_lq(rng, T, n, m, limits="none")
    lq = lq.replace(u_ref=np.zeros((T, m)))
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 3.0])
    k_warm = rng.normal(size=(T, 2 * m))[:, ::2]  # not contiguous
    want = backward_pass(lq, 0.1, low, high, k_warm=np.ascontiguousarray(k_warm))
    for lo, hi in ((low.tolist(), high.tolist()), (np.array([-1, -2]), np.array([1, 3])),
                   (np.array([-1.0, 9.0, -2.0])[::2], np.array([1.0, 9.0, 3.0])[::2])):
        got = backward_pass(lq, 0.1, lo, hi, k_warm=k_warm)
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_array_equal(got.k, want.k)
        assert got.n_clamped == want.n_clamped
    assert want.n_clamped > 0  # the limits acted, so a wrong conversion would show


def test_compiled_box_qp_equals_reference():
    rng = np.random.default_rng(3)
    for _ in range(50):
        m = int(rng.integers(1, 7))
        M = rng.normal(size=(m, m))
        H = M @ M.T + 0.05 * np.eye(m)
        g = 3.0 * rng.normal(size=m)
        lo, hi = -rng.uniform(0.05, 1, m), rng.uniform(0.05, 1, m)
        lo[rng.random(m) < 0.25] = -np.inf
        x0 = rng.normal(size=m)
        x, free, ok = _lq_kernels.box_qp(H, g, lo, hi, x0)
        xr, freer = box_qp_reference(H, g, lo, hi, x0)
        assert ok
        np.testing.assert_allclose(x, xr, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(free, freer)


# ---------------------------------------------------- the reference against brute force ----


@pytest.mark.parametrize("seed", range(8))
def test_predicted_change_is_exact_for_the_returned_gains(seed):
    """dV0 + dV1 is the change of the quadratic model's cost under the returned (K, k) at
    alpha = 1, whatever the limits, mode or regulariser (Tassa et al. 2014, eq. 11): checked
    by rolling the linear model forward. It is never positive (k minimises a model whose
    curvature H >= Q_uu over a box that contains 0)."""
    rng = np.random.default_rng(seed)
    T, n, m = int(rng.integers(2, 8)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
    limits = ("none", "finite", "mixed")[seed % 3]
    quu = ("psd", "indefinite")[seed % 2]
    lq, low, high = random_lq(rng, T, n, m, quu=quu, limits=limits)
    for mode in ("boxqp", "clamp"):
        for fn in (backward_pass, backward_pass_reference):
            res = fn(lq, 3.0 if quu == "indefinite" else 1e-3, low, high, mode=mode)
            du = closed_loop_du(lq, res.K, res.k)
            assert model_cost(lq, du) == pytest.approx(res.dV.sum(), rel=1e-9, abs=1e-9)
            assert res.dV.sum() <= 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_reference_solves_the_lq_problem_exactly(seed):
    """No limits, lam ~ 0, a convex LQ model: k_t and K_t are the optimal first control of
    every tail problem and its derivative in dx_t (stacked least squares); the predicted
    change is the optimal cost change."""
    rng = np.random.default_rng(100 + seed)
    T, n, m = int(rng.integers(1, 8)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
    lq, low, high = random_lq(rng, T, n, m)
    res = backward_pass_reference(lq, 1e-12, low, high, mode="boxqp")
    for s in range(T):
        H, h, G = stacked_tail(lq, s)
        np.testing.assert_allclose(res.k[s], -np.linalg.solve(H, h)[:m], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(res.K[s], -np.linalg.solve(H, G)[:m], rtol=1e-8, atol=1e-9)
    H, h, _ = stacked_tail(lq, 0)
    U = -np.linalg.solve(H, h)
    np.testing.assert_allclose(closed_loop_du(lq, res.K, res.k).reshape(-1), U, rtol=1e-8,
                               atol=1e-9)
    assert res.dV.sum() == pytest.approx(0.5 * h @ U, rel=1e-8)  # = -1/2 h'H^-1 h
    assert res.n_clamped == 0
    # the compiled pass gives the same optimum
    got = backward_pass(lq, 1e-12, low, high, mode="clamp")
    np.testing.assert_allclose(got.k, res.k, rtol=1e-8, atol=1e-9)


def test_reference_matches_finite_horizon_lqr():
    """``finite_horizon_lqr`` minimises sum x'Qx + u'Ru + x_N'Q_N x_N with u_t = K[t] x_t:
    the same problem as lxx = 2Q, luu = 2R, v_xx = 2Q_N (1/2 factors) with zero
    gradients, and the same sign of K (both act as u = K x)."""
    rng = np.random.default_rng(11)
    n, m, T = 4, 2, 25
    A = rng.normal(size=(n, n))
    A *= 1.2 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    Mq, Mr = rng.normal(size=(n, n)), rng.normal(size=(m, m))
    Q, R = Mq @ Mq.T / n + 0.1 * np.eye(n), Mr @ Mr.T / m + 0.5 * np.eye(m)
    QN = 5.0 * Q
    lqr = finite_horizon_lqr(A, B, Q, R, QN, T)
    rep = lambda M: np.repeat(M[None], T, axis=0)  # noqa: E731
    lq = LQApproximation(x_ref=np.zeros((T + 1, n)), u_ref=np.zeros((T, m)), fx=rep(A),
                         fu=rep(B), lx=np.zeros((T, n)), lu=np.zeros((T, m)), lxx=rep(2 * Q),
                         luu=rep(2 * R), lux=np.zeros((T, m, n)), vx=np.zeros(n), vxx=2 * QN)
    inf = np.full(m, np.inf)
    for fn in (backward_pass_reference, backward_pass):
        res = fn(lq, 1e-12, -inf, inf, mode="clamp")
        np.testing.assert_allclose(res.K, lqr.K, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(res.k, 0.0, atol=1e-14)
        assert np.all(res.dV == 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_affine_dynamics_defect_is_accounted_for(seed):
    """With a defect fc (dx' = fx dx + fu du + fc, e.g. fitted dynamics) k_t and K_t are still
    the optimal first control of every tail problem and its derivative in dx_t (stacked least
    squares with the drift), on both passes."""
    rng = np.random.default_rng(200 + seed)
    T, n, m = int(rng.integers(1, 7)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
    lq, low, high = random_lq(rng, T, n, m, fc=True)
    for fn in (backward_pass_reference, backward_pass):
        res = fn(lq, 1e-12, low, high, mode="clamp")
        for s in range(T):
            H, h, G = stacked_tail(lq, s, fc=lq.fc)
            np.testing.assert_allclose(res.k[s], -np.linalg.solve(H, h)[:m], rtol=1e-8,
                                       atol=1e-9)
            np.testing.assert_allclose(res.K[s], -np.linalg.solve(H, G)[:m], rtol=1e-8,
                                       atol=1e-9)
    # the drift matters: without it the feed-forward terms differ
    plain = backward_pass(lq.replace(fc=None), 1e-12, low, high, mode="clamp")
    assert not np.allclose(plain.k, res.k)


def test_regularisation_clamps_negative_curvature():
    """T = 1, n = 1 by hand: Q_uu = luu + fu' v_xx fu; negative eigenvalues become lam."""
    z = np.zeros
    lq = LQApproximation(x_ref=z((2, 1)), u_ref=z((1, 2)), fx=np.ones((1, 1, 1)),
                         fu=np.array([[[1.0, 0.0]]]), lx=z((1, 1)), lu=np.array([[1.0, 2.0]]),
                         lxx=z((1, 1, 1)), luu=np.array([[[1.0, 0.0], [0.0, -4.0]]]),
                         lux=np.array([[[0.5], [1.0]]]), vx=z(1), vxx=np.array([[2.0]]))
    inf = np.full(2, np.inf)
    lam = 0.5
    # Q_uu = diag(1 + 2, -4) -> H = diag(3 + lam, 0 + lam); Q_u = (1, 2);
    # Q_ux = lux + fu' v_xx fx = (0.5 + 2, 1)
    for fn in (backward_pass, backward_pass_reference):
        for mode in ("boxqp", "clamp"):
            res = fn(lq, lam, -inf, inf, mode=mode)
            np.testing.assert_allclose(res.k[0], [-1 / 3.5, -2 / 0.5], rtol=1e-14)
            np.testing.assert_allclose(res.K[0, :, 0], [-2.5 / 3.5, -1 / 0.5], rtol=1e-14)
            k = res.k[0]
            np.testing.assert_allclose(res.dV, [k @ [1, 2], 0.5 * (3 * k[0]**2 - 4 * k[1]**2)],
                                       rtol=1e-14)
            np.testing.assert_array_equal(res.Quu[0], [[3.0, 0.0], [0.0, -4.0]])  # unregularised


def test_one_dimensional_box_step_is_clipped_newton_step():
    """m = 1 by hand: k = clip(-Q_u / H, low - u_ref, high - u_ref); a clamped control gets
    no feedback."""
    z = np.zeros
    T = 3
    lq = LQApproximation(x_ref=z((T + 1, 1)), u_ref=np.array([[0.0], [0.5], [-0.2]]),
                         fx=np.ones((T, 1, 1)), fu=np.ones((T, 1, 1)), lx=z((T, 1)),
                         lu=np.array([[-4.0], [1.0], [0.1]]), lxx=z((T, 1, 1)),
                         luu=np.ones((T, 1, 1)), lux=np.full((T, 1, 1), 0.25), vx=z(1),
                         vxx=z((1, 1)))
    # V = 0 at T; Q at t = 2: Quu = 1, Qu = 0.1 -> k = -0.1 free (bounds -0.8, 1.2)
    low, high = np.array([-1.0]), np.array([1.0])
    for fn in (backward_pass, backward_pass_reference):
        res = fn(lq, 1e-12, low, high, mode="boxqp")
        assert res.k[2, 0] == pytest.approx(-0.1, rel=1e-9)
        assert res.K[2, 0, 0] == pytest.approx(-0.25, rel=1e-9)
        # t = 0 pushes hard upwards (Q_u ~ -4, Q_uu ~ 1): k_0 clipped at high - u_ref = 1,
        # clamped, so no feedback; t = 1, 2 are free
        assert res.k[0, 0] == 1.0 and np.all(res.K[0] == 0.0)
        assert res.n_clamped == 1


# ------------------------------------------------------------------------------ box QP ----


def test_box_qp_reference_matches_lbfgsb():
    rng = np.random.default_rng(0)
    n_at_bound = 0
    for _ in range(40):
        m = int(rng.integers(1, 7))
        M = rng.normal(size=(m, m))
        H = M @ M.T + 0.05 * np.eye(m)
        g = 3.0 * rng.normal(size=m)
        lo, hi = -rng.uniform(0.05, 1, m), rng.uniform(0.05, 1, m)
        lo[rng.random(m) < 0.2] = -np.inf
        hi[rng.random(m) < 0.2] = np.inf
        x0 = rng.normal(size=m) * 2
        x, free = box_qp_reference(H, g, lo, hi, x0)
        bounds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
                  for a, b in zip(lo, hi)]
        ref = minimize(lambda z, H=H, g=g: 0.5 * z @ H @ z + g @ z, np.zeros(m),
                       jac=lambda z, H=H, g=g: H @ z + g, bounds=bounds, method="L-BFGS-B",
                       options=dict(ftol=1e-15, gtol=1e-12, maxiter=10000))
        np.testing.assert_allclose(x, ref.x, atol=1e-6)
        assert 0.5 * x @ H @ x + g @ x <= ref.fun + 1e-10
        assert np.all(x >= lo) and np.all(x <= hi)
        grad = H @ x + g
        at_lo, at_hi = x <= lo, x >= hi
        pushed_out = (at_lo & (grad > 0)) | (at_hi & (grad < 0))
        np.testing.assert_array_equal(free, ~pushed_out)
        assert np.all(np.abs(grad[free]) < 1e-7)  # KKT: zero gradient on the free set
        n_at_bound += int(np.sum(~free))
    assert n_at_bound > 10


# -------------------------------------------------------------------- non-finite data ----


@pytest.mark.parametrize("field,t0,expected", [
    ("lu", 3, 3),      # Q_u at t0
    ("luu", 0, 0),     # Q_uu at t0
    ("lux", 4, 4),     # Q_ux at t0
    ("fu", 2, 2),      # Q_u, Q_uu, Q_ux at t0
    ("lxx", 3, 2),     # V_xx at t0 -> Q_uu at t0 - 1
    ("lx", 4, 3),      # V_x at t0 -> Q_u at t0 - 1
    ("fx", 2, 2),      # Q_ux = lux + fu' V_xx fx at t0
    ("vxx", None, 5),  # terminal Hessian -> Q_uu at T - 1
    ("fc", 2, 2),      # V_x + V_xx fc at t0 -> Q_u at t0
    ("lxx", 0, -1),    # only Q_xx at t = 0: nothing uses it, the pass succeeds
])
@pytest.mark.parametrize("fn", [backward_pass, backward_pass_reference])
@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_non_finite_q_gives_fail_t(field, t0, expected, fn):
    rng = np.random.default_rng(9)
    T, n, m = 6, 3, 2
    lq, low, high = random_lq(rng, T, n, m, limits="finite", fc=True)
    bad = getattr(lq, field).copy()
    if t0 is None:
        bad[0, 0] = np.nan
    else:
        bad[t0].flat[0] = np.inf if field == "fu" else np.nan
    broken = lq.replace(**{field: bad})
    clean = fn(lq, 0.1, low, high)
    res = fn(broken, 0.1, low, high)
    assert res.fail_t == expected
    after = slice(expected + 1, None) if expected >= 0 else slice(None)
    # steps after the failing one are those of the clean problem; the rest are left zero
    np.testing.assert_allclose(res.K[after], clean.K[after], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.k[after], clean.k[after], rtol=1e-12, atol=1e-14)
    if expected >= 0:
        assert np.all(res.K[:expected + 1] == 0) and np.all(res.k[:expected + 1] == 0)
