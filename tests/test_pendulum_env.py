"""Pendulum environments: API, physics against an accurate ODE solution, costs, derivatives."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import gpslab  # noqa: F401
from gpslab.costs import Cost
from gpslab.simulator import as_simulator, fd_hessians, fd_jacobians

IDS = ["gpslab/Pendulum-track-state-v0", "gpslab/Pendulum-energy-v0",
       "gpslab/Pendulum-custom-behavior-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)
    assert env.unwrapped.observation_space.dtype == np.float32


def _ode(t, y, u, m=1.0, l=1.0, b=0.0, g=9.81):
    th, thd = y
    return [thd, (u - b * thd - m * g * l * np.sin(th)) / (m * l * l)]


@pytest.mark.parametrize("u", [0.0, 1.5, -3.0])
def test_rk4_matches_accurate_ode_solution(u):
    env = gymnasium.make(IDS[0], integrator="rk4", b=0.3, max_speed=100.0).unwrapped
    x0 = np.array([0.4, -0.2])
    ref = solve_ivp(_ode, (0, 1.0), x0, args=(u, 1.0, 1.0, 0.3), rtol=1e-11, atol=1e-12).y[:, -1]
    x = x0.copy()
    for _ in range(100):
        x = env.step_state(x, [u])
    assert abs(x[0] - ref[0]) < 1e-7 and abs(x[1] - ref[1]) < 1e-7


def test_semi_implicit_converges_first_order_to_ode():
    x0 = np.array([1.0, 0.0])
    ref = solve_ivp(_ode, (0, 1.0), x0, args=(0.0,), rtol=1e-11, atol=1e-12).y[:, -1]
    errs = []
    for dt in (0.01, 0.005):
        env = gymnasium.make(IDS[0], dt=dt).unwrapped
        x = x0.copy()
        for _ in range(round(1.0 / dt)):
            x = env.step_state(x, [0.0])
        errs.append(np.abs(x - ref).max())
    assert errs[0] < 0.02
    assert 1.6 < errs[0] / errs[1] < 2.4  # halving dt halves the error: first order


def test_semi_implicit_step_is_velocity_first():
    env = gymnasium.make(IDS[0]).unwrapped
    th, thd, u, dt = 0.3, 0.5, 1.0, 0.01
    x = env.step_state(np.array([th, thd]), [u])
    thd_new = thd + dt * (u - 9.81 * np.sin(th))
    assert np.allclose(x, [th + dt * thd_new, thd_new], atol=1e-14)


def test_wrapping_and_clipping():
    env = gymnasium.make(IDS[0], max_torque=5.0).unwrapped
    x = env.step_state(np.array([[np.pi - 1e-3, 6.99]]), np.array([[100.0]]))[0]
    assert -np.pi <= x[0] < np.pi and x[0] < 0  # crossed the top: wrapped to the negative side
    assert x[1] == pytest.approx(7.0)  # velocity clipped at max_speed
    # torque clipped to the limit: 100 acts like 5
    a = env.step_state(np.array([[0.1, 0.0]]), np.array([[100.0]]))
    b = env.step_state(np.array([[0.1, 0.0]]), np.array([[5.0]]))
    assert np.array_equal(a, b)
    env.reset()
    _, _, _, _, info = env.step([100.0])
    ref = env.step_state(np.array([np.pi / 2, 0.0]), [5.0])
    assert np.allclose(info["state"], ref)


def test_step_state_is_pure_and_batched():
    env = gymnasium.make(IDS[0]).unwrapped
    env.reset()
    before = env.get_state()
    rng = np.random.default_rng(0)
    X, U = rng.uniform(-3, 3, (50, 2)), rng.uniform(-10, 10, (50, 1))
    batched = env.step_state(X, U)
    single = np.array([env.step_state(X[i], U[i]) for i in range(50)])
    assert np.array_equal(batched, single)
    assert np.array_equal(env.get_state(), before)


def test_analytic_jacobians_and_hessians_match_finite_differences():
    sim = as_simulator(gymnasium.make(IDS[0], b=0.2))
    rng = np.random.default_rng(1)
    x, u = rng.uniform([-3, -5], [3, 5], (20, 2)), rng.uniform(-8, 8, (20, 1))
    A, B = sim.dynamics_jacobians(x, u)
    Af, Bf = fd_jacobians(sim.step_state, x, u, diff=sim.state_difference)
    assert np.allclose(A, Af, atol=1e-7) and np.allclose(B, Bf, atol=1e-7)
    for an, fd in zip(sim.dynamics_hessians(x, u), fd_hessians(sim.step_state, x, u,
                                                                diff=sim.state_difference)):
        assert np.allclose(an, fd, atol=1e-5)
    # where the velocity clip is active (|thd| pushed past max_speed) and where the torque clip is
    x = np.array([[0.3, 6.99], [-0.2, -6.99], [0.1, 2.0]])
    u = np.array([[9.0], [-9.0], [50.0]])
    A, B = sim.dynamics_jacobians(x, u)
    Af, Bf = fd_jacobians(sim.step_state, x, u, diff=sim.state_difference)
    assert np.allclose(A, Af, atol=1e-7) and np.allclose(B, Bf, atol=1e-7)
    assert np.all(A[:2, 1] == 0) and np.all(B[:, :, 0] == 0)


@pytest.mark.parametrize("env_id,kwargs", [
    (IDS[0], {"cost": "intermediate"}), (IDS[0], {"cost": "time_varying"}),
    (IDS[0], {"cost": "final_only"}), (IDS[1], {"energy_hessian": "exact"}), (IDS[2], {}),
])
def test_cost_derivatives_match_finite_differences(env_id, kwargs):
    cost = gymnasium.make(env_id, **kwargs).unwrapped.cost
    rng = np.random.default_rng(2)
    # stay clear of the angle-error wrap (opposite the goal) and the custom-behaviour band edge
    mag = np.where(rng.random(30) < 0.5, rng.uniform(0.1, 0.7, 30), rng.uniform(0.9, 2.5, 30))
    x = np.column_stack([mag * rng.choice([-1, 1], 30), rng.uniform(-5, 5, 30)])
    u, t = rng.uniform(-5, 5, (30, 1)), rng.integers(0, cost.horizon, 30)
    an, fd = cost.running_derivatives(x, u, t), Cost.running_derivatives(cost, x, u, t)
    for name, a, f in zip(an._fields, an, fd):
        assert np.allclose(a, f, rtol=1e-4, atol=1e-5), name
    an, fd = cost.terminal_derivatives(x), Cost.terminal_derivatives(cost, x)
    for name, a, f in zip(an._fields, an, fd):
        assert np.allclose(a, f, rtol=1e-4, atol=1e-5), name


def test_episode_return_equals_minus_trajectory_cost():
    env = gymnasium.make(IDS[0], horizon=50, cost="time_varying")
    sim = env.unwrapped
    obs, info = env.reset(seed=0)
    xs, us, total = [info["state"]], [], 0.0
    rng = np.random.default_rng(3)
    for t in range(50):
        u = rng.uniform(-10, 10, 1)
        obs, r, term, trunc, info = env.step(u)
        xs.append(info["state"])
        us.append(u)
        total += r
        assert not term and trunc == (t == 49)
    assert total == pytest.approx(-sim.cost.total(np.array(xs), np.array(us)), rel=1e-12)
    assert np.allclose(sim.state_from_observation(obs), xs[-1], atol=1e-6)


@pytest.mark.parametrize("env_id", IDS)
def test_maps_between_observation_state_action_and_control(env_id):
    env = gymnasium.make(env_id)
    sim = env.unwrapped
    assert sim.observation_is_state is False  # (cos, sin, thd) is not (th, thd)
    obs, info = env.reset(options={"state": [2.5, -1.0]})
    assert obs.shape == (3,) and info["state"].shape == (2,)
    np.testing.assert_allclose(sim.state_from_observation(obs), info["state"], atol=1e-6)
    a = np.random.default_rng(7).uniform(-10, 10, (5, 1))
    u = sim.action_to_control(a)
    np.testing.assert_array_equal(u, a)  # actions are torques already
    assert u is not a
    np.testing.assert_array_equal(sim.control_to_action(u), a)
    np.testing.assert_array_equal(sim.control_to_action([[25.0], [-30.0]]), [[10.0], [-10.0]])
    with pytest.raises(ValueError, match="action must have shape"):
        sim.action_to_control(np.zeros(2))
    with pytest.raises(ValueError, match="u must have shape"):
        sim.control_to_action(1.0)


def test_analytic_jacobians_simulate_no_transitions(monkeypatch):
    sim = gymnasium.make(IDS[0]).unwrapped
    assert sim.jacobian_transitions == 0
    steps = []
    physics_step = sim.physics.step
    monkeypatch.setattr(sim.physics, "step", lambda x, u: steps.append(len(x)) or physics_step(x, u))
    x = np.array([[0.3, -0.2], [2.0, 1.0]])
    u = np.array([[1.0], [-2.0]])
    sim.dynamics_jacobians(x, u)
    sim.dynamics_hessians(x, u)
    assert sum(steps) == sim.jacobian_transitions * len(x)
    sim.step_state(x, u)  # the counter does see simulated transitions
    assert sum(steps) == len(x)


def test_reset_start_goal_and_options():
    env = gymnasium.make(IDS[0])
    obs, info = env.reset()
    assert np.allclose(info["state"], [np.pi / 2, 0.0])
    _, info = env.reset(options={"state": [0.1, 0.2]})
    assert np.allclose(info["state"], [0.1, 0.2])
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"bogus": 1})
    noisy = gymnasium.make(IDS[0], start_noise=0.1)
    a = noisy.reset(seed=5)[1]["state"]
    b = noisy.reset(seed=5)[1]["state"]
    c = noisy.reset(seed=6)[1]["state"]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_energy_gauss_newton_hessian_is_psd_and_gradient_exact():
    gn = gymnasium.make(IDS[1]).unwrapped.cost
    ex = gymnasium.make(IDS[1], energy_hessian="exact").unwrapped.cost
    rng = np.random.default_rng(4)
    x = np.column_stack([rng.uniform(-3, 3, 40), rng.uniform(-6, 6, 40)])
    u, t = np.zeros((40, 1)), np.arange(40)
    a, b = gn.running_derivatives(x, u, t), ex.running_derivatives(x, u, t)
    assert np.allclose(a.lx, b.lx) and not np.allclose(a.lxx, b.lxx)
    assert np.all(np.linalg.eigvalsh(a.lxx) >= -1e-12)
    assert np.any(np.linalg.eigvalsh(b.lxx) < -1e-6)  # the exact one is indefinite somewhere
    with pytest.raises(ValueError, match="energy_hessian"):
        gymnasium.make(IDS[1], energy_hessian="newton")


def test_energy_cost_zero_on_goal_manifold():
    env = gymnasium.make(IDS[1]).unwrapped
    p = env.physics
    # a state with the upright energy but elsewhere on the manifold: hanging with enough speed
    thd = np.sqrt(4 * p.m * p.g * p.l / p.inertia)
    assert env.cost.terminal(np.array([[0.0, thd]]))[0] == pytest.approx(0.0, abs=1e-9)
    assert env.cost.terminal(np.array([[0.0, 0.0]]))[0] > 1.0


def test_custom_behavior_cost_only_penalises_outside_band():
    cost = gymnasium.make(IDS[2]).unwrapped.cost
    t = np.array([100, 100])
    inside = cost.running(np.array([[0.5, 1.0], [-0.7, -1.0]]), np.zeros((2, 1)), t)
    assert np.allclose(inside, 0.0)
    outside = cost.running(np.array([[1.2, 1.0]]), np.zeros((1, 1)), t[:1])
    assert outside[0] > 0


@pytest.mark.parametrize("kwargs,match", [
    ({"dt": -0.01}, "dt"), ({"horizon": 0}, "horizon"), ({"max_torque": 0.0}, "max_torque"),
    ({"m": float("nan")}, "m"), ({"integrator": "euler"}, "integrator"),
    ({"start": [0.0]}, "start"), ({"cost": "bogus"}, "cost"), ({"render_mode": "ansi"}, "render_mode"),
    ({"wp": -1.0}, "wp"),
])
def test_bad_kwargs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gymnasium.make(IDS[0], **kwargs)


def test_nan_action_raises():
    env = gymnasium.make(IDS[0])
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step([np.nan])


def test_render_and_video(tmp_path):
    from gpslab.envs.rendering import record_video

    env = gymnasium.make(IDS[0], render_mode="rgb_array", horizon=20)
    env.reset()
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame != 255).any()
    path = record_video(env, np.zeros((20, 1)), tmp_path / "roll.mp4")
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError, match="rgb_array"):
        record_video(gymnasium.make(IDS[0]), np.zeros((3, 1)), tmp_path / "x.mp4")


@pytest.mark.parametrize("mode", ["intermediate", "final_only", "time_varying"])
def test_compiled_cost_and_derivatives_equal_the_numpy_ones(mode):
    import ctypes

    cost = gymnasium.make(IDS[0], cost=mode, horizon=60).unwrapped.cost
    rng = np.random.default_rng(5)
    x = np.column_stack([rng.uniform(-3, 3, 61), rng.uniform(-7, 7, 61)])
    u = rng.uniform(-10, 10, (60, 1))
    nc = cost.native_cost()
    assert nc is not None
    dp = ctypes.POINTER(ctypes.c_double)
    run, term = nc.running, nc.terminal  # ctypes function pointers, callable from Python
    p = np.ascontiguousarray(nc.params, dtype=float)

    def ptr(a):
        return np.ascontiguousarray(a, dtype=float).ctypes.data_as(dp)

    total = sum(run(ptr(x[t]), ptr(u[t]), t, ptr(p)) for t in range(60)) + term(ptr(x[60]), ptr(p))
    assert total == pytest.approx(cost.total(x, u), rel=1e-12)
    t = np.arange(60)
    for a, b in zip(cost.running_derivatives(x[:60], u, t),
                    cost._running_derivatives_numpy(x[:60], u, t)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    for a, b in zip(cost.terminal_derivatives(x), cost._terminal_derivatives_numpy(x)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
