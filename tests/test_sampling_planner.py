"""MPC's sampling planner (predictive sampling, CEM, MPPI): it reaches the LQR optimum of a
window on a linear-quadratic problem, reproduces its nominal plan with one noiseless sample,
counts its transitions where the simulator steps, is seeded, refuses bad settings by name,
plans where states have no difference, keeps InvertedPendulum-v5 up, and runs from Hydra."""

from __future__ import annotations

import numpy as np
import pytest

from gpslab.algos import MPC, MPCSettings
from gpslab.costs import Cost


class QuadraticCost(Cost):
    """x'Qx + u'Ru per step, x'Qf x at the window's end."""

    def __init__(self, Q, R, Qf):
        self.Q, self.R, self.Qf = Q, R, Qf
        self.state_dim, self.action_dim = Q.shape[0], R.shape[0]

    def running(self, x, u, t):
        x, u = np.atleast_2d(x), np.atleast_2d(u)
        return np.einsum("bi,ij,bj->b", x, self.Q, x) + np.einsum("bi,ij,bj->b", u, self.R, u)

    def terminal(self, x):
        x = np.atleast_2d(x)
        return np.einsum("bi,ij,bj->b", x, self.Qf, x)


class DoubleIntegrator:
    """x' = A x + B u (position, velocity; force), limits wide enough never to bind. Counts the
    rows it steps (``calls``); ``difference_error`` set: it declares no state difference, and
    ``state_difference`` raises (the sampling planner must never call it)."""

    def __init__(self, limit=100.0, difference_error=None):
        dt = 0.1
        self.A = np.array([[1.0, dt], [0.0, 1.0]])
        self.B = np.array([[0.5 * dt * dt], [dt]])
        self.state_dim, self.action_dim, self.dt = 2, 1, dt
        self.action_low, self.action_high = np.array([-limit]), np.array([limit])
        self.cost = QuadraticCost(np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0]))
        self.difference_error = difference_error
        self._x = np.zeros(2)
        self.calls = 0

    def get_state(self):
        return self._x.copy()

    def set_state(self, x):
        self._x = np.array(x, dtype=float)

    def step_state(self, x, u):
        self.calls += np.atleast_2d(x).shape[0]
        u = np.clip(np.atleast_2d(u), self.action_low, self.action_high)
        return np.atleast_2d(x) @ self.A.T + u @ self.B.T

    def state_difference(self, a, b):
        if self.difference_error:
            raise AssertionError("state_difference called on a simulator without differences")
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)


def lqr_window_optimum(sim, x0, H):
    """The optimal cost and controls (H, 1) of the window by the finite-horizon Riccati
    recursion (no limits: they never bind here)."""
    A, B, c = sim.A, sim.B, sim.cost
    P, gains = c.Qf, []
    for _ in range(H):
        K = -np.linalg.solve(c.R + B.T @ P @ B, B.T @ P @ A)
        P = c.Q + A.T @ P @ (A + B @ K)
        gains.append(K)
    x, us = np.array(x0, dtype=float), []
    for K in gains[::-1]:
        us.append(K @ x)
        x = A @ x + B @ us[-1]
    return float(x0 @ P @ x0), np.array(us)


def window_cost(sim, x0, u):
    """The cost of controls u (H, 1) from x0, rolled out here (not through gpslab)."""
    x, J = np.array(x0, dtype=float), 0.0
    for ut in u:
        J += float(x @ sim.cost.Q @ x + ut @ sim.cost.R @ ut)
        x = sim.A @ x + sim.B @ ut
    return J + float(x @ sim.cost.Qf @ x)


def plan_once(model, x0, u_start=None, cold=True):
    H, m = model.window, model.action_dim
    u0 = np.zeros((H, m)) if u_start is None else u_start
    return model.planner.plan(np.asarray(x0, dtype=float), 0, u0, cold=cold, deadline=None,
                              init=np.zeros((H, m)))


@pytest.mark.parametrize("method,options", [
    ("cem", dict(samples=128, noise=0.02, elites=16, min_noise=1e-6)),
    ("mppi", dict(samples=64, noise=0.005, temperature=0.005)),
])
def test_one_plan_reaches_the_lqr_optimum_of_the_window(method, options):
    sim, x0, H = DoubleIntegrator(), np.array([1.0, -0.5]), 20
    J_opt, u_opt = lqr_window_optimum(sim, x0, H)
    assert np.abs(u_opt).max() < 0.1 * sim.action_high[0]  # the limits do not bind
    assert J_opt == pytest.approx(window_cost(sim, x0, u_opt), rel=1e-12)
    model = MPC(sim, window=H, planner="sampling", first_iterations=40, seed=0,
                sampling=dict(method=method, knots=10, interpolation="cubic", **options))
    u, J, iterations = plan_once(model, x0)
    assert iterations == 40 and u.shape == (H, 1)
    assert J == pytest.approx(window_cost(sim, x0, u), rel=1e-9)  # the cost it reports is true
    assert J_opt * (1 - 1e-9) <= J <= 1.03 * J_opt  # within 3 % of the optimum
    zero = window_cost(sim, x0, np.zeros((H, 1)))
    assert J < J_opt + 0.05 * (zero - J_opt)  # and not near where it started


@pytest.mark.parametrize("interpolation", ["zero", "linear", "cubic"])
@pytest.mark.parametrize("method", ["predictive", "cem", "mppi"])
def test_one_noiseless_sample_returns_its_nominal_plan_exactly(interpolation, method):
    from scipy.interpolate import CubicHermiteSpline

    sim, H, K = DoubleIntegrator(limit=2.0), 10, 4
    rng = np.random.default_rng(0)
    u_start = rng.uniform(-1.5, 1.5, size=(H, 1))
    x0 = np.array([0.3, -0.2])
    settings = dict(method=method, samples=1, noise=0.0, interpolation=interpolation, elites=1)
    # a knot at every step: the plan is the start itself, bit for bit
    full = MPC(sim, window=H, planner="sampling", first_iterations=3,
               sampling=dict(settings, knots=H))
    u, J, _ = plan_once(full, x0, u_start)
    np.testing.assert_array_equal(u, u_start)
    assert J == pytest.approx(window_cost(sim, x0, u_start), rel=1e-12)
    # K knots (at steps 0, 3, 6, 9): the spline through the start's controls there
    model = MPC(sim, window=H, planner="sampling", first_iterations=3,
                sampling=dict(settings, knots=K))
    u, J, _ = plan_once(model, x0, u_start)
    np.testing.assert_array_equal(u, model.planner.controls(model.planner.V @ u_start))
    np.testing.assert_array_equal(model.planner.knots, u_start[[0, 3, 6, 9]])
    q, steps, tau = u_start[[0, 3, 6, 9], 0], np.arange(H), np.array([0.0, 3.0, 6.0, 9.0])
    if interpolation == "zero":
        expected = q[[0, 0, 0, 1, 1, 1, 2, 2, 2, 3]]
    elif interpolation == "linear":
        expected = np.interp(steps, tau, q)
    else:  # Hermite with finite-difference slopes: one-sided at the ends, averaged inside
        d = np.diff(q) / 3.0
        slopes = np.concatenate([[d[0]], 0.5 * (d[:-1] + d[1:]), [d[-1]]])
        expected = np.clip(CubicHermiteSpline(tau, q, slopes)(steps), -2.0, 2.0)
    np.testing.assert_allclose(u[:, 0], expected, rtol=0, atol=1e-12)
    assert J == pytest.approx(window_cost(sim, x0, u), rel=1e-12)


@pytest.mark.parametrize("method,check,extra", [("predictive", True, 0), ("cem", True, 1),
                                                ("mppi", True, 1), ("mppi", False, 0)])
def test_transitions_are_counted_where_the_simulator_steps(method, check, extra):
    # a cold step runs first_iterations rounds of `samples` rollouts of the window; cem and
    # mppi roll their final average out once more (check_average)
    sim = DoubleIntegrator()
    N, H, rounds = 8, 12, 3
    model = MPC(sim, window=H, planner="sampling", first_iterations=rounds,
                iterations_per_step=2, sampling=dict(method=method, samples=N, elites=4,
                                                     check_average=check))
    sim.calls = 0
    model.predict_state(np.array([1.0, 0.0]), episode_start=np.array([True]))
    assert model.num_timesteps == sim.calls == (N * rounds + extra) * H
    assert model.step_transitions == [sim.calls] and model.step_iterations == [rounds]
    model.predict_state(np.array([0.9, -0.1]), state=np.array([1]))  # a warm step: 2 rounds
    assert model.num_timesteps == sim.calls == (N * (rounds + 2) + 2 * extra) * H
    s = model.summary()
    assert s["planner"] == "sampling" and s["iterations_per_step"] == (rounds + 2) / 2
    assert s["transitions_per_step"] == sim.calls / 2 and s["control_steps"] == 2


def closed_loop_actions(seed, steps=6, **options):
    sim = DoubleIntegrator(limit=2.0)
    model = MPC(sim, window=10, planner="sampling", seed=seed, **options)
    x, state, acts = np.array([1.0, -0.5]), None, []
    for k in range(steps):
        a, state = model.predict_state(x, state=state, episode_start=np.array([k == 0]))
        acts.append(a)
        x = sim.step_state(x[None], np.atleast_2d(a))[0]
    return np.array(acts)


@pytest.mark.parametrize("method", ["predictive", "cem", "mppi"])
def test_same_seed_same_actions_another_seed_others(method):
    options = dict(sampling=dict(method=method, samples=8, elites=4, noise=0.1))
    a = closed_loop_actions(3, **options)
    assert np.all(a != 0.0)  # the plans moved off the zero start
    np.testing.assert_array_equal(a, closed_loop_actions(3, **options))
    assert not np.array_equal(a, closed_loop_actions(4, **options))


def test_bad_settings_are_refused_naming_the_field():
    sim = DoubleIntegrator()
    for sampling, name in (({"samples": 0}, "sampling.samples"),
                           ({"samples": 2.5}, "sampling.samples"),
                           ({"noise": -0.1}, "sampling.noise"),
                           ({"method": "cem", "samples": 4, "elites": 5}, "sampling.elites"),
                           ({"method": "annealing"}, "sampling.method"),
                           ({"interpolation": "quintic"}, "sampling.interpolation"),
                           ({"knots": 0}, "sampling.knots"),
                           ({"temperature": 0.0}, "sampling.temperature"),
                           ({"min_noise": -1.0}, "sampling.min_noise"),
                           ({"bogus": 1}, "sampling.bogus")):
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            MPC(sim, planner="sampling", sampling=sampling)
    with pytest.raises(ValueError, match="planner must be one of"):
        MPC(sim, planner="gradient")
    with pytest.raises(ValueError, match="sampling must be a mapping"):
        MPCSettings(sampling=3)
    # elites only bound the cem method; the defaults fill in what is not given
    assert MPCSettings(sampling={"samples": 4}).sampling["elites"] == 8
    assert MPCSettings(sampling={"samples": 4}).sampling_settings().method == "predictive"


def test_a_simulator_without_state_differences_plans_only_by_sampling():
    why = "joints ['root'] are free or ball joints (quaternions)"
    sim = DoubleIntegrator(difference_error=why)
    with pytest.raises(ValueError, match=r"free or ball joints"):
        MPC(sim, planner="ilqr")
    for option, name in (({"terminal": "lqr", "goal": [0.0, 0.0]}, "terminal='lqr'"),
                         ({"lqr_start": True, "goal": [0.0, 0.0]}, "lqr_start")):
        with pytest.raises(ValueError, match=f"{name}.*needs state differences.*free or ball"):
            MPC(sim, planner="sampling", **option)
    model = MPC(sim, planner="sampling", window=10, sampling=dict(samples=8))
    x = np.array([1.0, 0.0])
    for k in range(5):  # state_difference raises if it is ever called
        a, _ = model.predict_state(x, state=np.array([k]), episode_start=np.array([k == 0]))
        x = sim.step_state(x[None], np.atleast_2d(a))[0]
    assert model.summary()["control_steps"] == 5 and abs(x[0]) < 1.0


def test_save_load_keeps_the_planner_and_its_settings(tmp_path):
    sim = DoubleIntegrator()
    options = dict(window=10, planner="sampling", seed=5,
                   sampling=dict(method="mppi", samples=8, knots=4, interpolation="linear"))
    model = MPC(sim, **options)
    path = model.save(tmp_path / "sampling_mpc")
    loaded = MPC.load(path, env=sim)
    assert loaded.settings == model.settings and loaded.settings.planner == "sampling"
    assert loaded.settings.sampling["method"] == "mppi" and loaded.planner.name == "sampling"
    x = np.array([1.0, -0.5])
    a, _ = loaded.predict_state(x, episode_start=np.array([True]))
    b, _ = MPC(sim, **options).predict_state(x, episode_start=np.array([True]))
    np.testing.assert_array_equal(a, b)  # the file's seed: the same plan as a fresh model's


def test_inverted_pendulum_v5_stays_up_and_rollouts_are_counted(in_tmp_dir):
    from gpslab.adapters import make_adapter

    sim = make_adapter("InvertedPendulum-v5")
    rows = []
    if callable(getattr(sim, "rollout", None)):  # an independent count of MuJoCo's rollouts
        raw_rollout = sim.rollout

        def rollout(x0, u):
            rows.append(np.shape(u)[0] * np.shape(u)[1])
            return raw_rollout(x0, u)

        sim.rollout = rollout
    model = MPC(sim, planner="sampling", window=10, iterations_per_step=1, first_iterations=5,
                seed=0, sampling=dict(knots=3, interpolation="linear"))  # 32 samples, noise 0.05
    env = sim.env
    obs, _ = env.reset(seed=0)
    state, ret = None, 0.0
    for k in range(100):
        action, state = model.predict(obs, state=state, episode_start=np.array([k == 0]))
        obs, r, terminated, truncated, _ = env.step(action)
        ret += float(r)
        if terminated:
            break
    assert ret == 100.0  # reward 1 per step, never terminated: the pole stayed within 0.2 rad
    assert model.num_timesteps == sum(model.step_transitions) == 32 * 10 * (5 + 99)
    if rows:
        assert sum(rows) == model.num_timesteps
    s = model.summary()
    assert s["planner"] == "sampling" and s["ms_per_step_median"] > 0
    assert s["control_period_ms"] == pytest.approx(40.0)


def test_gps_train_composes_and_runs_the_sampling_planner(tmp_path):
    import json

    from hydra import compose, initialize_config_module

    from gpslab.scripts.train import run

    overrides = ["experiment=track_state", "algo=mpc", "mode=eval", "algo.horizon=30",
                 "algo.window=20", "algo.planner=sampling", "algo.sampling.samples=32",
                 "algo.sampling.method=cem", "output.plots=false", "verbose=0",
                 "name=sampling_planner"]
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=overrides)
        with pytest.raises(Exception, match=r"algo\.sampling\.samples"):
            compose("train", overrides=[*overrides, "algo.sampling.samples=abc"])
    summary = run(cfg, tmp_path / "run")
    assert summary["planner"] == "sampling" and summary["control_steps"] == 30
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["planner"] == "sampling"
    # cem: 32 rollouts of the 20-step window per round, and the final average once more
    first, later = cfg.algo.first_iterations, cfg.algo.iterations_per_step
    assert summary["transitions_per_step"] == pytest.approx(
        (32 * (first + 29 * later) + 30) * 20 / 30)


def test_plans_on_a_mujoco_model_with_a_free_joint(in_tmp_dir):
    import gymnasium

    from gpslab.adapters import MujocoAdapter

    # Ant-v5's torso is a free joint: no state difference in R^n, so no iLQR; sampling plans
    ant = MujocoAdapter(gymnasium.make("Ant-v5"),
                        reward=lambda x, u: x[:, 15] - 0.01 * np.sum(u * u, axis=1))  # x velocity
    with pytest.raises(ValueError, match="free or ball"):
        MPC(ant, planner="ilqr", window=5)
    model = MPC(ant, planner="sampling", window=5, first_iterations=3, iterations_per_step=1,
                seed=0, sampling=dict(samples=8))
    ant.env.reset(seed=0)
    x = ant.get_state()
    zero = float(ant.cost.total(*_rollout(ant, x, np.zeros((5, 8)))))
    a, _ = model.predict_state(x, episode_start=np.array([True]))
    assert a.shape == (8,) and np.all(np.abs(a) <= 1.0)
    assert model.num_timesteps == 8 * 5 * 3
    # the plan's reported cost is its own rollout's, and beats the zero start it began from
    assert model.planner.cost == pytest.approx(
        float(ant.cost.total(*_rollout(ant, x, model.planner.u_plan))), rel=1e-9)
    assert model.planner.cost < zero


def _rollout(sim, x0, u):
    """States (H+1, n) and controls (H, m) of u from x0, one step_state call per step."""
    xs = [np.asarray(x0, dtype=float)]
    for ut in u:
        xs.append(np.asarray(sim.step_state(xs[-1][None], ut[None]), dtype=float)[0])
    return np.array(xs), np.asarray(u, dtype=float)


@pytest.mark.parametrize("planner", ["ilqr", "sampling"])
def test_time_budget_summary_and_plot_data_for_either_planner(planner):
    sim = DoubleIntegrator(limit=2.0)
    x = np.array([1.0, -0.5])
    tight = MPC(sim, window=8, planner=planner, first_iterations=4, iterations_per_step=3,
                time_budget_ms=1e-6, sampling=dict(samples=4))
    free = MPC(sim, window=8, planner=planner, first_iterations=4, iterations_per_step=3,
               sampling=dict(samples=4))
    for model in (tight, free):
        state = None
        for k in range(3):
            _, state = model.predict_state(x, state=state, episode_start=np.array([k == 0]))
    assert tight.step_iterations == [1, 1, 1]  # the step's first iteration always runs
    if planner == "sampling":
        assert free.step_iterations == [4, 3, 3]
    s = free.summary()
    assert s["planner"] == planner == free.planner.name
    assert s["final_cost"] == free.planner.cost and np.isfinite(s["final_cost"])
    plot = free.plot_data()
    assert plot["x"].shape == (9, 2) and plot["u"].shape == (8, 1)
    assert s["final_cost"] == pytest.approx(window_cost(sim, x, plot["u"]), rel=1e-9)
    np.testing.assert_allclose(plot["x"][0], x)


def test_unchecked_mppi_plans_the_weighted_average():
    """``check_average=False``: the plan is the weighted average of the candidates' knots (the
    published MPPI update), recomputed here from the round's candidates and costs."""
    from gpslab.algos.sampling_planner import SamplingPlanner

    sim = DoubleIntegrator()
    model = MPC(sim, window=10, planner="sampling", first_iterations=1, seed=3,
                sampling=dict(method="mppi", samples=6, check_average=False, temperature=0.5))
    planner = model.planner
    assert isinstance(planner, SamplingPlanner)
    seen = {}
    original = planner._update

    def spy(cand, J, mean, std):
        seen.update(cand=cand.copy(), J=J.copy())
        return original(cand, J, mean, std)

    planner._update = spy
    model.predict_state(np.array([1.0, 0.5]), episode_start=np.array([True]))
    J = seen["J"]
    w = np.exp(-(J - J.min()) / (0.5 * (J.max() - J.min())))
    q = np.einsum("r,rkm->km", w / w.sum(), seen["cand"])
    np.testing.assert_allclose(planner.knots, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(planner.u_plan, planner.controls(q), rtol=0, atol=1e-12)
