"""SimulatorAdapter: iLQR drives Gymnasium's own Pendulum-v1 through state get/set and the
env's own ``step`` (its physics are not reimplemented here)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from gpslab.adapters import RewardCost, SimulatorAdapter
from gpslab.algos import ILQR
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
    np.testing.assert_allclose(d.lx[0], [2 * 0.1, 0.0], atol=1e-6)
    np.testing.assert_allclose(d.luu[0], [[0.002]], atol=1e-5)


def test_registered_pendulum_v1_steps_every_row_at_once_bit_equal_to_the_env():
    """The registered adapter's batched step (one numpy call for all rows) against Gymnasium's
    own ``step`` row by row, over the whole state box, speed limit and torque clipping
    included."""
    from gpslab.adapters import make_adapter as registered

    sim = registered("Pendulum-v1")
    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(20261220)
    x = np.column_stack([rng.uniform(-7, 7, 2000), rng.uniform(-9, 9, 2000)])
    u = rng.uniform(-3, 3, (2000, 1))
    ref = np.empty_like(x)
    for i in range(len(x)):
        env.state = x[i].copy()
        env.step(u[i].copy())
        ref[i] = env.state
    out = sim.step_state(x, u)
    np.testing.assert_array_equal(out, ref)
    assert np.any(np.abs(ref[:, 1]) == 8.0)  # the speed limit was exercised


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


# -- registered adapters and files of adapter-trained models --------------------------------------
def test_registered_adapters_are_made_in_one_call():
    from gpslab.adapters import ADAPTERS, MujocoAdapter, make_adapter

    sim = make_adapter("Pendulum-v1")
    assert isinstance(sim, SimulatorAdapter) and sim.adapter_id == "Pendulum-v1"
    obs, _ = sim.env.reset(seed=2)
    np.testing.assert_allclose(sim.state_from_observation(obs), [
        np.arctan2(np.sin(sim.get_state()[0]), np.cos(sim.get_state()[0])), sim.get_state()[1]],
        atol=1e-6)  # float32 observation
    # the recipe's cost is Pendulum-v1's reward: the env's own rewards along a rollout
    x, u = sim.get_state(), np.array([0.7])
    _, r, *_ = sim.env.step(u)
    assert sim.cost.running(x[None], u[None], np.zeros(1))[0] == pytest.approx(-r, rel=1e-12)
    ip = make_adapter(gymnasium.make("InvertedPendulum-v5"))
    assert isinstance(ip, MujocoAdapter) and ip.adapter_id == "InvertedPendulum-v5"
    plain = make_adapter(gymnasium.make("InvertedDoublePendulum-v5"))  # MuJoCo, unregistered
    assert isinstance(plain, MujocoAdapter) and plain.adapter_id is None
    assert sorted(ADAPTERS) == ["InvertedPendulum-v5", "Pendulum-v1",
                                "dm_control/pendulum-swingup-v0"]
    with pytest.raises(ValueError, match="registered"):
        make_adapter(gymnasium.make("MountainCarContinuous-v0"))
    with pytest.raises(ValueError, match="env_id must be one of"):
        make_adapter("CartPole-v1")
    with pytest.raises(ValueError, match="kwargs"):
        make_adapter(gymnasium.make("Pendulum-v1"), g=9.81)


def test_adapter_trained_ilqr_file_in_a_fresh_process(tmp_path):
    """ILQR.load without env cannot map observations and says env= is needed; with the
    registered adapter it acts exactly as the model that was saved."""
    import json
    import subprocess
    import sys

    from gpslab.adapters import make_adapter

    sim = make_adapter("Pendulum-v1")
    sim.reset(seed=0)
    x0 = np.array([np.pi, 0.0])
    model = ILQR(sim, horizon=40, x0=x0, init="constant", init_value=1.0, max_iter=10).learn()
    path = model.save(tmp_path / "ilqr_pendulum_v1")
    obs = np.array([[np.cos(a), np.sin(a), w] for a, w in ((3.0, 0.1), (0.5, -1.0))])
    state = np.array([0, 7])
    want, _ = model.predict(obs, state=state)
    code = f"""
import json, warnings, numpy as np
from gpslab.adapters import make_adapter
from gpslab.algos import ILQR
obs = np.array({obs.tolist()}); state = np.array([0, 7])
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    bare = ILQR.load({str(path)!r})
try:
    bare.predict(obs, state=state)
    err = None
except ValueError as exc:
    err = str(exc)
with_env = ILQR.load({str(path)!r}, env=make_adapter("Pendulum-v1"))
a, _ = with_env.predict(obs, state=state)
print(json.dumps(dict(err=err, warned=[str(x.message) for x in w], actions=a.tolist())))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["err"] is not None and "env=" in got["err"]
    assert any("Pendulum-v1" in m and "env=" in m for m in got["warned"])
    np.testing.assert_array_equal(np.array(got["actions"]), want)
