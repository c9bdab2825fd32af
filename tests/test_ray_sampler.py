"""``sampler="ray"``: the simulator's steps on Ray actors give the local run's results bit for
bit (an on-policy MDGPS run, and SUPERball's MuJoCo transition; off-policy samples of a
simulator with a compiled rollout to rounding), with the same transition counts; bad options
are named."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import gpslab  # noqa: F401
from gpslab.algos import MDGPS

ray = pytest.importorskip("ray")

T = 30
CONDS = np.array([[np.pi / 2 - 0.2, 0.0], [np.pi / 2 + 0.2, 0.0], [np.pi / 2, 0.5]])
SMALL = dict(samples_per_condition=3, policy_iterations=40, hidden=(16,), init="modelfree",
             min_samples_per_cluster=10, iterations=2, seed=4)


@pytest.fixture(scope="module")
def ray_instance():
    # a new local instance of its own (never one another test or process started)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    yield
    ray.shutdown()


def make_env():
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying", horizon=T,
                          max_torque=5.0)


@pytest.mark.parametrize("on_policy", [False, True])
def test_ray_sampler_run_equals_the_local_run_bit_for_bit(ray_instance, on_policy):
    local = MDGPS(make_env(), CONDS, on_policy=on_policy, **SMALL).learn()
    remote = MDGPS(make_env(), CONDS, on_policy=on_policy, sampler="ray", ray_workers=2,
                   **SMALL)
    from gpslab.ray_sim import RaySimulator

    assert isinstance(remote.sim.sim, RaySimulator) and remote.sim.native_step is None
    calls = []
    step = remote.sim.sim.step_state
    object.__setattr__(remote.sim.sim, "step_state", lambda x, u: calls.append(len(x)) or
                       step(x, u))
    remote.learn()
    assert calls and max(calls) == len(CONDS) * SMALL["samples_per_condition"]  # all rows
    if on_policy:  # the network's samples take the same numpy path in both: the same bits
        assert [h["cost"] for h in remote.history] == [h["cost"] for h in local.history]
        assert [h["kl"] for h in remote.history] == [h["kl"] for h in local.history]
    else:  # the local controllers' samples take the compiled rollout, the workers numpy's
        for a, b in zip(remote.history, local.history):
            np.testing.assert_allclose(a["cost"], b["cost"], rtol=1e-12)
            np.testing.assert_allclose(a["kl"], b["kl"], rtol=1e-9)
    assert remote.num_timesteps == local.num_timesteps
    obs = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_array_equal(remote.predict(obs)[0], local.predict(obs)[0])


def test_superball_transition_on_workers_equals_the_local_one(ray_instance):
    from gpslab.ray_sim import RaySimulator
    from gpslab.simulator import as_simulator

    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=5, nthread=1)
    sim = as_simulator(env)
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    x = np.repeat(sim.get_state()[None], 5, axis=0)
    u = rng.uniform(sim.action_low, sim.action_high, size=(5, sim.action_dim))
    remote = RaySimulator(sim, env, workers=2)
    for _ in range(3):
        want, got = sim.step_state(x, u), remote.step_state(x, u)
        np.testing.assert_array_equal(got, want)
        assert not np.allclose(want, x)
        x = want
    remote.close()


@pytest.mark.parametrize("kw,match", [
    ({"sampler": "cluster"}, "sampler"), ({"sampler": "ray", "ray_workers": 0}, "ray_workers"),
    ({"sampler": "ray", "ray_address": 5}, "ray_address"),
])
def test_bad_sampler_options_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        MDGPS(make_env(), CONDS, **{**SMALL, **kw})


def test_an_env_without_a_spec_is_refused():
    from gpslab.ray_sim import RaySimulator

    env = type(make_env().unwrapped)(horizon=T)  # not made by gymnasium.make: no spec
    with pytest.raises(ValueError, match="gymnasium.make"):
        RaySimulator(env, env, workers=1)
