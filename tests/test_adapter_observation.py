"""The adapters' state -> observation maps, ``as_simulator``'s fallback to the registered
adapter, and MDGPS trained on Gymnasium's own Pendulum-v1 through it."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest

from gpslab.adapters import SimulatorAdapter, make_adapter
from gpslab.adapters.recipes import pendulum_v1_observation
from gpslab.algos import ILQR, MDGPS
from gpslab.algos.mdgps.dynamics import observe
from gpslab.simulator import CountedSimulator, as_simulator


def _random_states(rng, k, speed):
    return np.stack([rng.uniform(-3 * np.pi, 3 * np.pi, k), rng.uniform(-speed, speed, k)], 1)


# -- the observation maps -------------------------------------------------------------------------
def test_pendulum_v1_observation_is_what_step_returns():
    sim = make_adapter("Pendulum-v1")
    env, rng = sim.env, np.random.default_rng(0)
    obs0, _ = env.reset(seed=3)
    np.testing.assert_array_equal(sim.observation(sim.get_state()), obs0)  # reset's too
    seen, states = [], []
    for x in _random_states(rng, 25, 8.0):  # unwrapped angles: several turns either way
        sim.set_state(x)
        obs, *_ = env.step(rng.uniform(-2, 2, 1).astype(np.float32))
        seen.append(obs)
        states.append(sim.get_state())
    seen, states = np.array(seen), np.array(states)
    got = sim.observation(states)  # batched
    assert got.dtype == np.float32 and seen.dtype == np.float32 and got.shape == (25, 3)
    np.testing.assert_array_equal(got, seen)  # the same float32 numbers, not just close
    np.testing.assert_array_equal(sim.observation(states[4]), seen[4])  # one state (n,)
    np.testing.assert_array_equal(sim.observation(states.reshape(5, 5, 2)),
                                  seen.reshape(5, 5, 3))  # any leading shape
    # the counted simulator forwards it and MDGPS's observe uses it (as float64)
    np.testing.assert_array_equal(observe(CountedSimulator(sim), states), seen.astype(float))
    # and state_from_observation inverts it up to whole turns and float32 rounding
    back = sim.state_from_observation(got)
    np.testing.assert_allclose(sim.state_difference(back, states), 0.0, atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        sim.observation(np.zeros(3))


def test_dm_control_pendulum_observation_is_what_step_returns():
    sim = make_adapter("dm_control/pendulum-swingup-v0")
    env, rng = sim.env, np.random.default_rng(1)
    env.reset(seed=0)
    seen, states = [], []
    for x in _random_states(rng, 10, 6.0):
        sim.set_state(x)
        obs, *_ = env.step(rng.uniform(-1, 1, 1))
        seen.append(obs)
        states.append(sim.get_state())
    got = sim.observation(np.array(states))
    assert got.shape == (10, 3)
    np.testing.assert_allclose(got, np.array(seen), rtol=0, atol=1e-12)
    np.testing.assert_allclose(observe(CountedSimulator(sim), np.array(states)), np.array(seen),
                               atol=1e-12)


def test_simulator_adapter_observation_argument():
    env = gymnasium.make("Pendulum-v1")
    env.reset(seed=0)
    pend = env.unwrapped
    pieces = dict(get_state=lambda: np.array(pend.state, dtype=float),
                  set_state=lambda x: setattr(pend, "state", np.array(x, dtype=float)),
                  reward=lambda x, u: -x[:, 0] ** 2)
    assert not hasattr(SimulatorAdapter(env, **pieces), "observation")  # none given: none
    X = _random_states(np.random.default_rng(2), 6, 5.0)
    want = pendulum_v1_observation(X)
    per_state = SimulatorAdapter(env, observation=lambda x: pendulum_v1_observation(x[None])[0],
                                 batched_observation=False, **pieces)
    np.testing.assert_array_equal(per_state.observation(X), want)
    np.testing.assert_array_equal(per_state.observation(X[0]), want[0])
    bad = SimulatorAdapter(env, observation=lambda x: np.array([np.cos(x[0]), x[1]]), **pieces)
    with pytest.raises(ValueError, match="batched_observation=False"):
        bad.observation(X)  # a per-state map called with a batch is caught, not misread
    with pytest.raises(TypeError, match="observation must be callable"):
        SimulatorAdapter(env, observation=3, **pieces)


# -- as_simulator's fallback ---------------------------------------------------------------------
def test_as_simulator_falls_back_to_the_registered_adapter():
    env = gymnasium.make("Pendulum-v1")
    sim = as_simulator(env)
    assert isinstance(sim, SimulatorAdapter) and sim.adapter_id == "Pendulum-v1"
    assert sim.env is env and (sim.state_dim, sim.action_dim, sim.horizon) == (2, 1, 200)
    env.reset(seed=5)
    np.testing.assert_array_equal(sim.get_state(), env.unwrapped.state)  # drives that env
    by_id = as_simulator("Pendulum-v1")
    assert isinstance(by_id, SimulatorAdapter) and by_id.env.spec.id == "Pendulum-v1"
    assert as_simulator(sim) is sim  # a simulator passes through


@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCarContinuous-v0"])
def test_as_simulator_still_names_what_a_foreign_env_lacks(env_id):
    with pytest.raises(TypeError, match=r"does not expose the gpslab simulator interface "
                                        r"\(missing: state_dim, action_dim, .*state_difference\)"):
        as_simulator(gymnasium.make(env_id))
    with pytest.raises(TypeError, match="SimulatorAdapter"):
        as_simulator(env_id)


def test_ilqr_takes_pendulum_v1_directly():
    env = gymnasium.make("Pendulum-v1")
    model = ILQR(env, x0=np.array([0.3, 0.0]), horizon=20, max_iter=3)
    assert model.env is env and model.env_id == "Pendulum-v1"
    assert isinstance(model.sim, CountedSimulator) and isinstance(model.sim.sim, SimulatorAdapter)
    model.learn()
    assert model.cost < model.cost_init and model.num_timesteps > 0


# -- MDGPS on Pendulum-v1 ------------------------------------------------------------------------
def _count_rows(sim):
    """Wrap the adapter's step_state with an independent count of the rows it steps."""
    seen = {"rows": 0}
    inner = sim.step_state

    def step_state(x, u):
        seen["rows"] += np.atleast_2d(x).shape[0]
        return inner(x, u)

    sim.step_state = step_state
    return seen


@pytest.fixture(scope="module")
def tiny_mdgps():
    env = gymnasium.make("Pendulum-v1")  # the Gymnasium env itself: as_simulator's fallback
    x0s = np.array([[2.5, 0.3], [-1.0, -0.5]])
    model = MDGPS(env, conditions=x0s, seed=0, init="modelfree", horizon=25, iterations=2,
                  samples_per_condition=3, policy_iterations=60, hidden=(16,),
                  min_samples_per_cluster=10)
    assert model.env is env and model.env_id == "Pendulum-v1" and model.num_timesteps == 0
    assert isinstance(model.sim, CountedSimulator) and isinstance(model.sim.sim, SimulatorAdapter)
    seen = _count_rows(model.sim.sim)  # counted independently, below the counted simulator
    before = model.policy.act(pendulum_v1_observation(x0s).astype(float)).copy()
    model.learn()
    return model, seen, x0s, before


def test_tiny_mdgps_trains_and_counts_every_transition(tiny_mdgps):
    model, seen, x0s, before = tiny_mdgps
    assert model.obs_dim == 3 and model.env.spec.id == "Pendulum-v1"
    assert len(model.history) == 2 and all(np.isfinite(h["policy_loss"]) for h in model.history)
    assert model.num_timesteps == seen["rows"] == 2 * 2 * 3 * 25  # iterations * C * S * T
    after = model.policy.act(pendulum_v1_observation(x0s).astype(float))
    assert not np.allclose(after, before)  # the S-steps moved the network


def test_tiny_mdgps_predicts_on_env_observations(tiny_mdgps):
    model = tiny_mdgps[0]
    env = gymnasium.make("Pendulum-v1")
    obs = np.stack([env.reset(seed=s)[0] for s in range(7)])  # float32, (7, 3)
    states = model.sim.state_from_observation(obs)
    a, _ = model.predict(obs)
    assert a.shape == (7, 1) and np.all(np.abs(a) <= 2.0)
    # the network's input at run time (the env's observation) is its training input
    # observation(x) at the same state: the same actions
    want = np.clip(model.policy.act(model._inputs(states, 0)), -2.0, 2.0)
    np.testing.assert_allclose(a, want, rtol=0, atol=1e-6)
    one, _ = model.predict(obs[2])
    np.testing.assert_allclose(one, a[2], atol=1e-12)
    from gpslab.reports.episodes import run_episode

    ep = run_episode(gymnasium.make("Pendulum-v1"), model, seed=11)
    assert ep.steps == 200 and np.isfinite(ep.ret) and ep.ret < 0  # its own TimeLimit


def test_tiny_mdgps_save_load_in_a_fresh_process(tiny_mdgps, tmp_path):
    model = tiny_mdgps[0]
    path = model.save(tmp_path / "pv1")
    env = gymnasium.make("Pendulum-v1")
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    want, _ = model.predict(obs)
    np.save(tmp_path / "obs.npy", obs)
    code = (
        "import json, warnings, numpy as np, gymnasium\n"
        "from gpslab.algos import MDGPS\n"
        f"obs = np.load({str(tmp_path / 'obs.npy')!r})\n"
        f"m = MDGPS.load({str(path)!r}, env=gymnasium.make('Pendulum-v1'))\n"
        "print(type(m.sim.sim).__name__, m.env_id, json.dumps(m.predict(obs)[0].tolist()))\n"
        "with warnings.catch_warnings():\n"
        "    warnings.simplefilter('ignore')\n"
        f"    bare = MDGPS.load({str(path)!r})\n"
        "print(bare.env is None, json.dumps(bare.predict(obs)[0].tolist()))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.splitlines()
    name, env_id, with_env = out[0].split(" ", 2)
    assert (name, env_id) == ("SimulatorAdapter", "Pendulum-v1")
    np.testing.assert_allclose(json.loads(with_env), want, atol=1e-6)
    no_env, without = out[1].split(" ", 1)
    assert no_env == "True"  # Pendulum-v1 is not re-made from the file (not a gpslab id)
    np.testing.assert_allclose(json.loads(without), want, atol=1e-6)


def test_mdgps_without_an_observation_map_still_refuses():
    env = gymnasium.make("Pendulum-v1")
    env.reset(seed=0)
    pend = env.unwrapped
    sim = SimulatorAdapter(env, get_state=lambda: np.array(pend.state, dtype=float),
                           set_state=lambda x: setattr(pend, "state", np.array(x, dtype=float)),
                           reward=lambda x, u: -x[:, 0] ** 2)
    with warnings.catch_warnings(), pytest.raises(ValueError, match="SimulatorAdapter has no "
                                                                    "observation"):
        MDGPS(sim, conditions=np.zeros((1, 2)), init="modelfree", horizon=5)


@pytest.mark.parametrize("kind, env_id, obs_dim", [
    ("dm_control", "dm_control/cartpole-swingup-v0", 5),   # dict observation, flattened
    ("gymnasium", "InvertedDoublePendulum-v5", 9),         # sin/cos, clipped qvel, constraint
])
def test_configured_envs_observe_states_as_their_step_does(kind, env_id, obs_dim):
    """The map an env made from config gets (gpslab.adapters.observations): at every state an
    episode of random actions visits, exactly the observation the env's own step returned,
    batched, and the env's state left as it was."""
    from gpslab.adapters.configured import make_planning_env

    env = make_planning_env(kind, env_id)
    sim = as_simulator(env)
    assert not getattr(sim, "observation_is_state", False)
    env.action_space.seed(5)
    obs, _ = env.reset(seed=11)
    seen, states = [obs], [sim.get_state()]
    for _ in range(40):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
        seen.append(obs)
        states.append(sim.get_state())
    before = sim.get_state()
    got = sim.observation(np.array(states))
    assert got.shape == (len(states), obs_dim)
    np.testing.assert_allclose(got, np.array(seen), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sim.get_state(), before)
    np.testing.assert_allclose(sim.observation(np.array(states).reshape(2, -1, sim.state_dim)
                                               if len(states) % 2 == 0 else
                                               np.array(states)[None]).reshape(-1, obs_dim),
                               np.array(seen), atol=1e-12)  # leading dimensions kept
