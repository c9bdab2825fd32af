"""SimulatorAdapter: iLQR drives Gymnasium's own Pendulum-v1 through state get/set and the
env's own ``step`` (its physics are not reimplemented here)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from gpslab.algos import ILQR, RewardCost, SimulatorAdapter
from gpslab.simulator import as_simulator


def pendulum_v1_reward(x, u):
    """Pendulum-v1's reward, batched (theta = 0 is upright there)."""
    th = (x[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return -(th**2 + 0.1 * x[:, 1] ** 2 + 0.001 * u[:, 0] ** 2)


def obs_to_state(o):
    return np.stack([np.arctan2(o[..., 1], o[..., 0]), o[..., 2]], axis=-1)


def make_adapter(horizon=60, **kw):
    env = gymnasium.make("Pendulum-v1")
    env.reset(seed=0)
    pend = env.unwrapped
    sim = SimulatorAdapter(
        env, get_state=lambda: np.array(pend.state, dtype=float),
        set_state=lambda x: setattr(pend, "state", np.array(x, dtype=float)),
        horizon=horizon, state_from_observation=obs_to_state, angle_dims=[0],
        **({"reward": pendulum_v1_reward} | kw))
    return env, sim


def test_adapter_is_a_simulator_and_uses_the_envs_own_step():
    env, sim = make_adapter()
    assert as_simulator(sim) is sim
    assert (sim.state_dim, sim.action_dim, sim.dt) == (2, 1, env.unwrapped.dt)
    np.testing.assert_array_equal(sim.action_high, [2.0])
    before = sim.get_state()
    x = np.array([[0.1, 0.0], [np.pi, 1.0], [2.0, -3.0]])
    u = np.array([[1.0], [-5.0], [0.5]])  # -5 is clipped to -2 like the env does
    out = sim.step_state(x, u)
    np.testing.assert_array_equal(sim.get_state(), before)  # the env's state is restored
    for i in range(3):  # reference: the env stepped by hand
        env.unwrapped.state = x[i].copy()
        env.unwrapped.step(np.clip(u[i], -2, 2))
        np.testing.assert_array_equal(out[i], env.unwrapped.state)
    # the reward-derived cost: cost = -reward, finite-difference derivatives
    assert isinstance(sim.cost, RewardCost)
    np.testing.assert_allclose(sim.cost.running(x, u, np.zeros(3)),
                               -pendulum_v1_reward(x, np.clip(u, -2, 2)) +
                               0.001 * (u[:, 0] ** 2 - np.clip(u, -2, 2)[:, 0] ** 2))
    d = sim.cost.running_derivatives(x[:1], u[:1], np.zeros(1))
    np.testing.assert_allclose(d.l_x[0], [2 * 0.1, 0.0], atol=1e-6)
    np.testing.assert_allclose(d.l_uu[0], [[0.002]], atol=1e-5)


def test_ilqr_lowers_pendulum_v1_swing_up_cost():
    env, sim = make_adapter(horizon=60)
    x0 = np.array([np.pi, 0.0])  # at rest at the bottom (theta = 0 is upright in Pendulum-v1)
    # a small constant torque breaks the symmetry of rest at the bottom (zero gradient there)
    model = ILQR(sim, x0=x0, init="constant", init_value=1.0, max_iter=15).learn()
    assert model.cost < 0.9 * model.cost_init
    assert np.abs(model.u_bar).max() <= 2.0
    assert np.all(np.diff([h["cost"] for h in model.history if h["accepted"]]) <= 0)
    # closed loop on the real env through predict() gives the optimised cost
    env.reset(seed=0)
    env.unwrapped.state = x0.copy()
    obs = env.unwrapped._get_obs()
    state, ret = None, 0.0
    for _ in range(60):
        action, state = model.predict(obs, state=state)
        obs, r, *_ = env.step(action)
        ret += r
    assert -ret == pytest.approx(model.cost, rel=1e-3)


def test_batched_step_and_explicit_cost():
    env, sim0 = make_adapter()
    seen = []

    def step_batch(x, u):
        seen.append(x.shape[0])
        return sim0.step_state(x, u)

    env2, sim = make_adapter(step_batch=step_batch, cost=sim0.cost, reward=None)
    out = sim.step_state(np.zeros((5, 2)), np.ones((5, 1)))
    assert seen[-1] == 5 and out.shape == (5, 2)
    assert sim.cost is sim0.cost


def test_adapter_validation():
    env = gymnasium.make("Pendulum-v1")
    env.reset(seed=0)
    pend = env.unwrapped
    get = lambda: np.array(pend.state)  # noqa: E731
    put = lambda x: setattr(pend, "state", x)  # noqa: E731
    with pytest.raises(ValueError, match="cost"):
        SimulatorAdapter(env, get_state=get, set_state=put)
    with pytest.raises(TypeError, match="get_state"):
        SimulatorAdapter(env, get_state=None, set_state=put, reward=pendulum_v1_reward)
    with pytest.raises(ValueError, match="step"):
        SimulatorAdapter(None, get_state=get, set_state=put, reward=pendulum_v1_reward,
                         action_low=[-1], action_high=[1])
    with pytest.raises(ValueError, match="action_low"):
        SimulatorAdapter(env, get_state=get, set_state=put, reward=pendulum_v1_reward,
                         action_low=[1.0], action_high=[-1.0])
    with pytest.raises(TypeError, match="cost"):
        SimulatorAdapter(env, get_state=get, set_state=put, cost=object())


def test_ilqr_swings_pendulum_v1_up_with_a_longer_horizon():
    env, sim = make_adapter(horizon=200)
    model = ILQR(sim, x0=np.array([np.pi, 0.0]), init="constant", init_value=1.0,
                 max_iter=25).learn()
    th = (model.x_bar[:, 0] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(th).min() < 0.1  # it pumps energy in and gets over the top
    assert model.cost < 0.7 * model.cost_init
    assert np.abs(model.u_bar).max() <= 2.0
