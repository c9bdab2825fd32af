"""iLQR / DDP: references independent of the code under test (batch least squares, scipy),
the thesis's pendulum experiments, the SB3 contract (predict, callbacks, evaluate_policy,
save/load) and robustness (limits, divergence, bad arguments)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import gymnasium
import numpy as np
import pytest
from scipy.optimize import minimize

import gpslab  # noqa: F401
from gpslab import _lq_kernels
from gpslab.algos import ILQR, ILQRDivergenceError
from gpslab.costs import Cost, RunningDerivatives, TerminalDerivatives
from gpslab.serialization import PolicyFileError
from gpslab.simulator import as_simulator, counted, linearize, second_derivatives
from gpslab.trajectory import Trajectory

ENV_ID = "gpslab/Pendulum-track-state-v0"
GOAL = np.array([np.pi, 0.0])


def make_env(**kw):
    return gymnasium.make(ENV_ID, **kw)


def exp1_env():
    return make_env(cost="intermediate", horizon=240, max_torque=10.0)


def exp2_env():
    return make_env(cost="final_only", horizon=137, max_torque=5.0)


def wrapped_err(x, goal=GOAL):
    d = np.asarray(x, dtype=float) - goal
    d[..., 0] = (d[..., 0] + np.pi) % (2 * np.pi) - np.pi
    return d


@pytest.fixture(scope="module")
def exp2_model():
    return ILQR(exp2_env(), init="zeros", seed=0).learn()


# ------------------------------------------------------------ a linear-quadratic problem ----
class QuadCost(Cost):
    """0.5 (x-g)'Q(x-g) + 0.5 u'Ru + u'Nx per step (times no dt), 0.5 (x-g)'Qf(x-g) at the end."""

    def __init__(self, Q, R, N, Qf, g):
        self.Q, self.R, self.N, self.Qf, self.g = Q, R, N, Qf, g
        self.state_dim, self.action_dim = Q.shape[0], R.shape[0]

    def running(self, x, u, t):
        e = np.atleast_2d(x) - self.g
        u = np.atleast_2d(u)
        return (0.5 * np.einsum("bi,ij,bj->b", e, self.Q, e)
                + 0.5 * np.einsum("bi,ij,bj->b", u, self.R, u)
                + np.einsum("bi,ij,bj->b", u, self.N, np.atleast_2d(x)))

    def terminal(self, x):
        e = np.atleast_2d(x) - self.g
        return 0.5 * np.einsum("bi,ij,bj->b", e, self.Qf, e)

    def running_derivatives(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        B = x.shape[0]
        e = x - self.g
        rep = lambda M: np.broadcast_to(M, (B,) + M.shape).copy()  # noqa: E731
        return RunningDerivatives(self.running(x, u, t), e @ self.Q + u @ self.N,
                                  u @ self.R + x @ self.N.T, rep(self.Q), rep(self.R), rep(self.N))

    def terminal_derivatives(self, x):
        x = np.atleast_2d(x)
        return TerminalDerivatives(self.terminal(x), (x - self.g) @ self.Qf,
                                   np.broadcast_to(self.Qf, (x.shape[0], 2, 2)).copy())


class LinearSim:
    """x' = A x + B u + c (a discretised double integrator with drift), optional limits."""

    def __init__(self, limit=np.inf):
        dt = 0.1
        self.A = np.array([[1.0, dt], [-0.2 * dt, 1.0 - 0.1 * dt]])
        self.Bm = np.array([[0.5 * dt**2], [dt]])
        self.c = np.array([0.0, 0.01])
        self.state_dim, self.action_dim, self.dt = 2, 1, dt
        self.action_low, self.action_high = np.array([-limit]), np.array([limit])
        self.cost = QuadCost(np.diag([1.0, 0.1]), np.array([[0.05]]), np.array([[0.02, 0.01]]),
                             np.diag([50.0, 5.0]), np.array([1.0, 0.0]))
        self._x = np.zeros(2)
        self.calls = 0

    def get_state(self):
        return self._x.copy()

    def set_state(self, x):
        self._x = np.array(x, dtype=float)

    def step_state(self, x, u):
        self.calls += np.atleast_2d(x).shape[0]
        u = np.clip(np.atleast_2d(u), self.action_low, self.action_high)
        return np.atleast_2d(x) @ self.A.T + u @ self.Bm.T + self.c

    def state_difference(self, a, b):
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


def batch_lq(sim, x0, T):
    """Stacked problem: x = Sx x0 + Su U + s, J(U) = 0.5 U'HU + h'U + const; returns H, h, Su."""
    n, m = 2, 1
    A, B, c = sim.A, sim.Bm, sim.c
    Sx = np.zeros(((T + 1) * n, n))
    Su = np.zeros(((T + 1) * n, T * m))
    s = np.zeros((T + 1) * n)
    Sx[:n] = np.eye(n)
    for t in range(T):
        r, rn = slice(t * n, (t + 1) * n), slice((t + 1) * n, (t + 2) * n)
        Sx[rn] = A @ Sx[r]
        Su[rn] = A @ Su[r]
        Su[rn, t * m:(t + 1) * m] = B
        s[rn] = A @ s[r] + c
    cst = sim.cost
    Qbar = np.kron(np.eye(T + 1), cst.Q)
    Qbar[-n:, -n:] = cst.Qf
    Rbar = np.kron(np.eye(T), cst.R)
    Nbar = np.zeros((T * m, (T + 1) * n))
    for t in range(T):
        Nbar[t * m:(t + 1) * m, t * n:(t + 1) * n] = cst.N
    gbar = np.tile(cst.g, T + 1)
    H = Su.T @ Qbar @ Su + Rbar + Nbar @ Su + Su.T @ Nbar.T
    xa = Sx @ x0 + s  # the state part not depending on U
    h = Su.T @ Qbar @ (xa - gbar) + Nbar @ xa
    # u_0's dependence on x0 (for K_0): d(-H^-1 h)/dx0
    dh_dx0 = (Su.T @ Qbar + Nbar) @ Sx
    return H, h, dh_dx0


def test_ilqr_solves_lq_problem_in_one_iteration():
    sim, T = LinearSim(), 30
    x0 = np.array([0.0, 0.3])
    model = ILQR(sim, horizon=T, x0=x0, max_iter=1, lambda_init=1e-12, lambda_min=1e-12)
    model.learn()
    H, h, dh = batch_lq(sim, x0, T)
    u_ref = -np.linalg.solve(H, h)
    assert model.history[1]["accepted"] and model.history[1]["alpha"] == 1.0
    np.testing.assert_allclose(model.u_bar[:, 0], u_ref, rtol=1e-7, atol=1e-9)
    # feedback of the first step: u_0*(x0) = -(H^-1 dh/dx0)[0] x0 + const
    np.testing.assert_allclose(model.K[0], -np.linalg.solve(H, dh)[:1], rtol=1e-6, atol=1e-9)
    # the backward pass's expected improvement is exact for an LQ problem
    h1 = model.history[1]
    assert h1["actual_improvement"] == pytest.approx(h1["expected_improvement"], rel=1e-8)


def test_boxqp_matches_scipy_on_limited_lq_problem():
    sim, T = LinearSim(limit=0.4), 30
    x0 = np.array([0.0, 0.3])
    model = ILQR(sim, horizon=T, x0=x0, max_iter=50, tol=1e-12, tol_grad=1e-9).learn()
    H, h, _ = batch_lq(sim, x0, T)
    res = minimize(lambda U: 0.5 * U @ H @ U + h @ U, np.zeros(T), jac=lambda U: H @ U + h,
                   bounds=[(-0.4, 0.4)] * T, method="L-BFGS-B",
                   options=dict(ftol=1e-15, gtol=1e-12, maxiter=10000))
    np.testing.assert_allclose(model.u_bar[:, 0], res.x, atol=1e-5)
    assert np.abs(model.u_bar).max() <= 0.4
    assert np.sum(np.isclose(np.abs(model.u_bar), 0.4)) >= 3  # the limits are active
    assert model.converged


def test_box_qp_kernel_against_scipy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = int(rng.integers(1, 5))
        M = rng.normal(size=(m, m))
        H = M @ M.T + 0.1 * np.eye(m)
        g = rng.normal(size=m) * 3
        lo, hi = -rng.uniform(0.1, 1, m), rng.uniform(0.1, 1, m)
        x, free, ok = _lq_kernels.box_qp(H, g, lo, hi, np.zeros(m))
        ref = minimize(lambda z, H=H, g=g: 0.5 * z @ H @ z + g @ z, np.zeros(m),
                       jac=lambda z, H=H, g=g: H @ z + g, bounds=list(zip(lo, hi, strict=True)),
                       method="L-BFGS-B", options=dict(ftol=1e-15, gtol=1e-12))
        assert ok
        np.testing.assert_allclose(x, ref.x, atol=1e-6)
        at_bound = np.isclose(x, lo) | np.isclose(x, hi)
        assert np.all(free | at_bound)


def test_regularized_inverse_clamps_negative_eigenvalues():
    Q = np.array([[2.0, 0.0], [0.0, -3.0]])
    H, Hinv = _lq_kernels.regularized_inverse(Q, 0.5)
    np.testing.assert_allclose(H, np.diag([2.5, 0.5]))
    np.testing.assert_allclose(Hinv @ H, np.eye(2), atol=1e-12)


# -------------------------------------------------------------------------- derivatives ----
def test_fd_and_analytic_jacobians_agree():
    env = exp2_env()
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-4, 4, 50)])
    u = rng.uniform(-4.5, 4.5, (50, 1))
    sim = counted(as_simulator(env))
    A1, B1 = linearize(sim, x, u, derivatives="fd")
    assert sim.num_transitions == 50 * 2 * 3  # every perturbation row counts
    A2, B2 = linearize(sim, x, u, derivatives="env")
    assert sim.num_transitions == 50 * 2 * 3  # closed-form derivatives simulate nothing
    np.testing.assert_allclose(A1, A2, atol=1e-7)
    np.testing.assert_allclose(B1, B2, atol=1e-9)
    H1 = second_derivatives(sim, x, u, derivatives="fd")
    H2 = second_derivatives(sim, x, u, derivatives="env")
    for a, b in zip(H1, H2, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_fd_and_analytic_runs_reach_same_cost():
    env = exp2_env()
    a = ILQR(env, derivatives="analytic").learn()
    f = ILQR(env, derivatives="fd").learn()
    assert f.cost == pytest.approx(a.cost, rel=1e-4)


@pytest.mark.parametrize("integrator", ["semi_implicit", "rk4"])
def test_native_rollout_equals_step_state(integrator):
    env = make_env(cost="final_only", horizon=137, max_torque=5.0, integrator=integrator)
    native = ILQR(env, derivatives="fd", max_iter=8)
    plain = ILQR(env, derivatives="fd", max_iter=8, native=False)
    assert native.uses_native and not plain.uses_native
    np.testing.assert_array_equal(native.x_init, plain.x_init)
    native.learn()
    plain.learn()
    np.testing.assert_allclose(native.u_bar, plain.u_bar, atol=1e-10)
    alphas = [h["alpha"] for h in native.history[1:]]
    assert alphas == [h["alpha"] for h in plain.history[1:]] and len(alphas) == 8


# -------------------------------------------------------------------------- experiments ----
def test_experiment1_intermediate_cost_reaches_upright():
    model = ILQR(exp1_env(), init="constant", init_value=2.0).learn()
    err = wrapped_err(model.x_bar[-1])
    assert abs(err[0]) < 0.05 and abs(err[1]) < 0.1, err
    assert model.converged and model.cost < model.cost_init
    np.testing.assert_array_equal(model.u_init, 2.0)


def test_experiment2_final_only_reaches_upright(exp2_model):
    model = exp2_model
    err = wrapped_err(model.x_bar[-1])
    assert abs(err[0]) < 0.05 and abs(err[1]) < 0.1, err
    assert model.converged and model.n_iter <= 40
    np.testing.assert_array_equal(model.u_init, 0.0)
    # the reported cost is the env's own cost of the returned trajectory
    assert model.cost == pytest.approx(model.sim.cost.total(model.x_bar, model.u_bar), rel=1e-12)


def test_lq_model_predicts_the_last_steps(exp2_model):
    # near the optimum the LQ model of the backward pass is accurate: full steps whose actual
    # improvement equals the expected one (wrong derivatives or a wrong dV break this)
    last = [h for h in exp2_model.history if h["accepted"]][-2:]
    assert all(h["alpha"] == 1.0 for h in last)
    assert all(h["ratio"] == pytest.approx(1.0, abs=0.02) for h in last)
    assert exp2_model.history[0]["iteration"] == 0
    assert exp2_model.history[0]["cost"] == exp2_model.cost_init
    for key in ("lambda", "alpha", "grad_norm", "expected_improvement", "actual_improvement",
                "time_s"):
        assert key in exp2_model.history[-1]


def test_ddp_reaches_ilqr_cost(exp2_model):
    ddp = ILQR(exp2_env(), init="zeros", second_order=True).learn()
    assert ddp.cost == pytest.approx(exp2_model.cost, rel=0.01)
    ddp_fd = ILQR(exp2_env(), init="zeros", second_order=True, derivatives="fd").learn()
    assert ddp_fd.cost == pytest.approx(exp2_model.cost, rel=0.01)


def test_compare_ddp_reports_both():
    from gpslab.scripts.compare_ddp import compare_ddp

    res = compare_ddp(repeats=1)
    assert set(res) == {"ilqr", "ddp"}
    for r in res.values():
        assert r["iterations"] >= 1 and np.isfinite(r["cost"])
        assert r["iterations_to_target"] is not None
        assert r["iterations_to_target"] <= r["iterations"]
    assert res["ddp"]["cost"] == pytest.approx(res["ilqr"]["cost"], rel=0.01)


# ------------------------------------------------------------------------------ limits ----
@pytest.mark.parametrize("mode", ["boxqp", "clamp"])
def test_active_limits_and_float32_actions(mode):
    env = make_env(cost="intermediate", horizon=150, max_torque=1.5)
    model = ILQR(env, init="constant", init_value=5.0, control_limits=mode, max_iter=30).learn()
    assert np.isclose(np.abs(model.u_bar), 1.5).sum() > 10  # the limits matter here
    if mode == "boxqp":
        clamped = np.isclose(np.abs(model.u_bar), 1.5)[:, 0]
        # clamped controls with a gradient pushing outwards get no feedback
        assert np.any(np.all(model.K[clamped] == 0.0, axis=(1, 2)))
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, _ = env.reset(options={"state": rng.uniform([-np.pi, -3.0], [np.pi, 3.0])})
        state = None
        for _ in range(160):  # beyond the horizon too
            action, state = model.predict(obs, state=state)
            # rounding to the action space's float32 must not step over a limit
            assert action.dtype == np.float32 and np.all(np.abs(action) <= np.float32(1.5))
            obs, *_ = env.step(action)
    batch = np.array([env.unwrapped.observation(np.array([a, 6.0])) for a in (-3, 0, 3)])
    acts, _ = model.predict(batch, state=np.array([0, 50, 500]))
    assert acts.shape == (3, 1) and np.all(np.abs(acts) <= 1.5)


# ------------------------------------------------------------------------------ policy ----
def test_predict_reproduces_trajectory_and_rejects_perturbation(exp2_model):
    model, env = exp2_model, exp2_env()
    obs, _ = env.reset(seed=0)
    state, xs = None, [env.unwrapped.get_state()]
    for _ in range(137):
        action, state = model.predict(obs, state=state)
        obs, *_ = env.step(action)
        xs.append(env.unwrapped.get_state())
    assert np.abs(wrapped_err(np.array(xs), model.x_bar)).max() < 1e-3
    assert int(state[0]) == 137

    x0 = model.x0 + np.array([0.05, 0.0])
    closed, _ = model.rollout(x0)
    open_ = ILQR(exp2_env(), init=model.u_bar, x0=x0).x_init  # open-loop replay of u_bar
    e_closed = np.abs(wrapped_err(closed[-1])).sum()
    e_open = np.abs(wrapped_err(open_[-1])).sum()
    assert e_closed < e_open


def test_predict_batch_state_and_episode_start(exp2_model):
    model, sim = exp2_model, exp2_model.sim
    obs = np.stack([sim.observation(model.x_bar[t]) for t in (0, 5, 10)])
    a, st = model.predict(obs, state=np.array([0, 5, 10]))
    np.testing.assert_allclose(a[:, 0], model.u_bar[[0, 5, 10], 0], atol=1e-3)
    np.testing.assert_array_equal(st, [1, 6, 11])
    a2, st2 = model.predict(obs, state=np.array([0, 5, 10]), episode_start=[False, True, False])
    np.testing.assert_array_equal(st2, [1, 1, 11])
    a1, s1 = model.predict(obs[0])
    assert a1.shape == (1,) and s1.shape == (1,)
    with pytest.raises(ValueError, match="non-finite"):
        model.predict(np.full(3, np.nan))


def test_evaluate_policy_and_callbacks(exp2_model):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(exp2_env())
    mean, std = evaluate_policy(exp2_model, env, n_eval_episodes=2)
    assert mean == pytest.approx(-exp2_model.cost, rel=1e-3) and std < 1e-6

    class Counter(BaseCallback):
        def __init__(self):
            super().__init__()
            self.calls = {"start": 0, "step": 0, "end": 0}

        def _on_training_start(self):
            self.calls["start"] += 1
            assert self.model.get_env() is not None and self.logger is not None

        def _on_step(self):
            self.calls["step"] += 1
            assert "iteration" in self.locals
            return self.calls["step"] < 3  # stop after the third iteration

        def _on_training_end(self):
            self.calls["end"] += 1

    cb = Counter()
    model = ILQR(exp2_env(), max_iter=50).learn(callback=cb)
    assert cb.calls == {"start": 1, "step": 3, "end": 1}
    assert model.n_iter == 3 and model.stop_reason == "callback" and not model.converged
    assert cb.num_timesteps == model.num_timesteps

    seen = []
    ILQR(exp2_env(), max_iter=2).learn(callback=lambda lo, gl: seen.append(1) or True,
                                       progress_bar=True)
    assert len(seen) == 2
    cb2 = Counter()
    ILQR(exp2_env(), max_iter=2).learn(callback=[cb2])
    assert cb2.calls["step"] == 2


def test_total_timesteps_budget_and_counting():
    model = ILQR(exp2_env(), derivatives="fd", native=False)
    model.learn(total_timesteps=5000)
    assert model.stop_reason == "total_timesteps" and model.num_timesteps >= 5000
    # initial rollout T, then per iteration FD rows T*2(n+m) + line search A*T, and the FD
    # rows of the final gains when the last step was accepted
    per_iter = 137 * 6 + 10 * 137
    assert model.history[-1]["num_timesteps"] == 137 + model.n_iter * per_iter
    assert model.num_timesteps - model.history[-1]["num_timesteps"] in (0, 137 * 6)


def test_logger_writes_csv(tmp_path):
    """progress.csv holds the history: one row per iteration with its values, then the end."""
    # tol 0: the run goes on past convergence, where steps are rejected and lambda rises
    model = ILQR(exp2_env(), seed=0, tol=0.0, tol_grad=0.0, max_iter=20,
                 log_dir=tmp_path).learn()
    model.logger.close()
    with (tmp_path / "progress.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    steps = model.history[1:]
    assert model.n_iter == len(steps) == 20 and model.stop_reason == "max_iter"
    assert len(rows) == len(steps) + 1  # one row per iteration, then the end-of-learn row
    accepted = [r["train/accepted"] for r in rows[:-1]]
    assert accepted == [str(int(h["accepted"])) for h in steps]
    assert "0" in accepted and "1" in accepted
    for row, h in zip(rows, steps):
        assert int(row["time/iterations"]) == h["iteration"]
        assert int(row["time/total_timesteps"]) == h["num_timesteps"]
        assert float(row["time/iteration_ms"]) == 1e3 * h["time_s"]
        for key in ("cost", "lambda", "alpha", "grad_norm", "expected_improvement",
                    "actual_improvement", "ratio"):  # floats written exactly (repr)
            np.testing.assert_equal(float(row[f"train/{key}"]), float(h[key]), err_msg=key)
    costs = [float(r["train/cost"]) for r in rows[:-1]]
    assert costs[-1] == model.cost < costs[0] < model.cost_init
    assert all(b <= a for a, b in zip(costs, costs[1:]))  # a rejected step keeps the cost
    assert rows[-1]["train/converged"] == "0" and rows[-1]["time/iterations"] == ""


# ---------------------------------------------------------------------- initialisation ----
def test_initialisations(exp2_model):
    env = exp2_env()
    T = 137
    u = np.linspace(-1, 1, T)[:, None]
    m = ILQR(env, init=u)
    np.testing.assert_array_equal(m.u_init, u)
    np.testing.assert_array_equal(m.x_init[0], [np.pi / 2, 0.0])
    # a policy: the trained model reproduces its own controls
    p = ILQR(env, init=exp2_model)
    np.testing.assert_allclose(p.u_init, exp2_model.u_bar, atol=1e-3)
    assert p.cost_init == pytest.approx(exp2_model.cost, rel=1e-3)
    # a trajectory: its x is the first linearisation trajectory; the run still converges
    traj = Trajectory(exp2_model.x_bar, np.clip(exp2_model.u_bar * 0.8, -5, 5), 0.01)
    t = ILQR(env, init=traj).learn()
    assert t.cost == pytest.approx(exp2_model.cost, rel=1e-3)
    assert t.history[1]["accepted"]
    # x0 given
    x0 = np.array([0.3, 0.0])
    np.testing.assert_array_equal(ILQR(env, x0=x0).x_bar[0], x0)


def test_seed_makes_runs_reproducible():
    env = make_env(cost="final_only", horizon=80, max_torque=5.0, start_noise=0.2)
    a = ILQR(env, seed=3, max_iter=10).learn()
    b = ILQR(env, seed=3, max_iter=10).learn()
    c = ILQR(env, seed=4, max_iter=10)
    np.testing.assert_array_equal(a.u_bar, b.u_bar)
    np.testing.assert_array_equal(a.K, b.K)
    assert [h["cost"] for h in a.history] == [h["cost"] for h in b.history]
    assert not np.array_equal(a.x0, c.x0)


# ------------------------------------------------------------------------- persistence ----
def test_save_load_round_trip_in_fresh_process(tmp_path, exp2_model):
    path = exp2_model.save(tmp_path / "policy")
    assert path.suffix == ".safetensors"
    rng = np.random.default_rng(0)
    obs = np.stack([exp2_model.sim.observation(x) for x in exp2_model.x_bar[:20]])
    obs = obs + rng.normal(0, 0.01, obs.shape).astype(np.float32)
    times = np.arange(20)
    expected, _ = exp2_model.predict(obs, state=times)
    np.save(tmp_path / "obs.npy", obs)
    code = textwrap.dedent(f"""
        import json, numpy as np
        from gpslab.algos import ILQR
        m = ILQR.load({str(path)!r})
        a, s = m.predict(np.load({str(tmp_path / 'obs.npy')!r}), state=np.arange(20))
        print(json.dumps(dict(a=a.tolist(), s=s.tolist(), cost=m.cost, env=m.env_id,
                              conv=m.converged, n=len(m.history))))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    np.testing.assert_array_equal(np.array(got["a"], dtype=np.float32), expected)
    assert got["s"] == list(range(1, 21))
    assert got["cost"] == exp2_model.cost and got["env"] == ENV_ID and got["conv"]
    assert got["n"] == len(exp2_model.history)
    loaded = ILQR.load(path, env=exp2_env())
    for name in ("x_bar", "u_bar", "K", "k", "x_init", "u_init"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(exp2_model, name))
    assert loaded.settings == exp2_model.settings
    loaded.learn()  # a loaded model can continue training
    assert loaded.cost <= exp2_model.cost * (1 + 1e-9)


def test_load_rejects_corrupt_and_foreign_files(tmp_path, exp2_model):
    from safetensors.numpy import save_file

    text = tmp_path / "notes.safetensors"
    text.write_text("this is not a policy")
    with pytest.raises(PolicyFileError, match="not a readable"):
        ILQR.load(text)
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": np.zeros(3)}, str(foreign))
    with pytest.raises(PolicyFileError, match="no gpslab header"):
        ILQR.load(foreign)
    good = exp2_model.save(tmp_path / "good")
    blob = bytearray(good.read_bytes())
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(bytes(blob[: len(blob) // 2]))
    with pytest.raises(PolicyFileError):
        ILQR.load(corrupt)
    traj = Trajectory(exp2_model.x_bar, exp2_model.u_bar, 0.01).save(tmp_path / "traj")
    with pytest.raises(PolicyFileError, match="Trajectory"):
        ILQR.load(traj)
    with pytest.raises(PolicyFileError, match="does not exist"):
        ILQR.load(tmp_path / "missing.safetensors")


# --------------------------------------------------------------------------- validation ----
@pytest.mark.parametrize("kwargs, name", [
    (dict(horizon=0), "horizon"),
    (dict(max_iter=0), "max_iter"),
    (dict(tol=-1e-3), "tol"),
    (dict(lambda_min=1.0, lambda_max=1e-3), "lambda_min"),
    (dict(lambda_init=1e12), "lambda_init"),
    (dict(lambda_factor=1.0), "lambda_factor"),
    (dict(init="ones"), "init"),
    (dict(init=np.zeros((10, 1))), "init"),
    (dict(init=np.full((137, 1), np.nan)), "init"),
    (dict(control_limits="soft"), "control_limits"),
    (dict(derivatives="magic"), "derivatives"),
    (dict(alphas=[1.0, 2.0]), "alphas"),
    (dict(armijo=1.5), "armijo"),
    (dict(x0=[1.0]), "x0"),
    (dict(step_thresholds=(0.6, 0.2)), "step_thresholds"),
])
def test_bad_arguments_raise_value_error(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ILQR(exp2_env(), **kwargs)


def test_analytic_derivatives_require_env_support():
    with pytest.raises(ValueError, match="derivatives"):
        ILQR(LinearSim(), horizon=10, x0=np.zeros(2), derivatives="analytic")
    with pytest.raises(ValueError, match="horizon"):
        ILQR(LinearSim(), x0=np.zeros(2))


# --------------------------------------------------------------------------- divergence ----
class NaNBeyond:
    """The pendulum, but the simulator returns NaN once |theta_dot| exceeds a threshold."""

    def __init__(self, limit=4.0, **kw):
        self.env = exp2_env().unwrapped if not kw else make_env(**kw).unwrapped
        self.limit = limit
        for a in ("state_dim", "action_dim", "dt", "action_low", "action_high", "cost",
                  "horizon", "get_state", "set_state", "state_difference", "observation",
                  "state_from_observation"):
            setattr(self, a, getattr(self.env, a))

    def step_state(self, x, u):
        out = np.array(self.env.step_state(x, u), dtype=float)
        out[np.abs(out[..., 1]) > self.limit] = np.nan
        return out


def test_divergent_simulator_never_yields_nan_policy():
    # accepted progress leads towards states where the simulator returns NaN: such steps are
    # undone or rejected, lambda rises, and the result keeps what was gained
    sim = NaNBeyond(limit=5.0)
    model = ILQR(sim, derivatives="fd", max_iter=40).learn()
    for a in (model.u_bar, model.x_bar, model.K, model.k):
        assert np.all(np.isfinite(a))
    assert np.isfinite(model.cost) and model.cost < model.cost_init
    assert any(not h["accepted"] for h in model.history[1:])  # NaN candidates rejected
    assert any("step undone" in h.get("cause", "") for h in model.history)
    a, _ = model.predict(model.sim.observation(model.x0))
    assert np.all(np.isfinite(a))


def test_nonfinite_initial_rollout_raises_immediately():
    with pytest.raises(ILQRDivergenceError, match="initial rollout"):
        ILQR(NaNBeyond(limit=1.0), derivatives="fd")


def test_nan_everywhere_but_start_raises_divergence():
    class Bad(NaNBeyond):
        def step_state(self, x, u):
            out = np.array(self.env.step_state(x, u), dtype=float)
            out[np.any(np.atleast_2d(u) != 0.0, axis=-1)] = np.nan  # any control explodes
            return out

    with pytest.raises(ILQRDivergenceError, match="iteration"):
        ILQR(Bad(), derivatives="fd", max_iter=50).learn()
