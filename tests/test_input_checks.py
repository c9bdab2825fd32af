"""Bad input at the boundaries: observations and actions of the wrong shape, NaN actions,
numeric settings given as words. Each is refused with a ValueError/TypeError that names the
argument (or the config key) and what was expected, before any work; good input still works.
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from hydra import compose, initialize_config_module

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.algos import ILQR, MPC
from gpslab.validation import check_horizon

PENDULUM = "gpslab/Pendulum-track-state-v0"


@pytest.fixture(scope="module")
def ilqr():
    model = ILQR(PENDULUM, horizon=40, max_iter=3, seed=0)
    return model.learn()


def observation_of(theta, theta_dot):
    """The pendulum's observation [cos, sin, thd], written out here (not the env's map)."""
    return np.array([np.cos(theta), np.sin(theta), theta_dot])


# ---------------------------------------------------------------------------------------------
# predict: the observation's shape against the env's observation_space
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(7,), (4,), (2,), (2, 2), (5, 4), (1, 1, 3), ()])
def test_ilqr_predict_refuses_observations_of_the_wrong_shape(ilqr, shape):
    """(7,) and (4,) used to return an action, (2,) an IndexError."""
    obs = np.zeros(shape)
    msg = rf"^observation must have shape \(3,\) or \(B, 3\) .*got {re_shape(shape)}$"
    with pytest.raises(ValueError, match=msg):
        ilqr.predict(obs)


def re_shape(shape):
    return "\\(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + "\\)"


def test_ilqr_predict_refuses_non_numbers(ilqr):
    with pytest.raises(TypeError, match=r"^observation must be an array of numbers"):
        ilqr.predict("abc")


def test_ilqr_predict_accepts_one_or_a_batch_of_observations(ilqr):
    states = np.array([[1.6, 0.1], [2.0, -0.3], [np.pi, 0.0]])
    obs = np.stack([observation_of(*x) for x in states])
    a_batch, t = ilqr.predict(obs)
    assert a_batch.shape == (3, 1) and np.array_equal(t, np.ones(3))
    a_state, _ = ilqr.predict_state(states)  # the same law on the states themselves
    np.testing.assert_allclose(a_batch, a_state, rtol=1e-6, atol=1e-6)
    a_one, _ = ilqr.predict(obs[1])
    assert a_one.shape == (1,)
    np.testing.assert_allclose(a_one, a_state[1], rtol=1e-6, atol=1e-6)


def test_mpc_shares_the_observation_check():
    mpc = MPC(PENDULUM, window=10, first_iterations=1, iterations_per_step=1, seed=0)
    with pytest.raises(ValueError, match=r"^observation must have shape \(3,\) or \(B, 3\)"):
        mpc.predict(np.zeros(7))
    a, _ = mpc.predict(observation_of(np.pi / 2, 0.0))
    assert a.shape == (1,) and np.all(np.isfinite(a))


# ---------------------------------------------------------------------------------------------
# The pendulum env: step and state_from_observation
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def pendulum():
    env = gymnasium.make(PENDULUM).unwrapped
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("action", [np.zeros(2), np.zeros((1, 2)), np.zeros((3, 1)),
                                    np.zeros(0), [1.0, 2.0]])
def test_pendulum_step_refuses_actions_of_the_wrong_shape(pendulum, action):
    """Used to raise numpy's 'cannot reshape array of size 2 into shape (1,1)'."""
    shape = np.shape(action)
    with pytest.raises(ValueError, match=rf"^action must have shape \(1,\) .*got shape "
                                         rf"{re_shape(shape)}$"):
        pendulum.step(action)


@pytest.mark.parametrize("action", [np.nan, [np.nan], [np.inf], [[-np.inf]]])
def test_pendulum_step_refuses_non_finite_actions(pendulum, action):
    x = pendulum.get_state()
    with pytest.raises(ValueError, match=r"^action must be finite"):
        pendulum.step(action)
    np.testing.assert_array_equal(pendulum.get_state(), x)  # nothing happened


def test_pendulum_step_refuses_words(pendulum):
    with pytest.raises(TypeError, match=r"^action must be a number or an array of shape \(1,\)"):
        pendulum.step("abc")


def test_pendulum_step_takes_one_torque_in_any_size_one_shape(pendulum):
    outs = []
    for action in (2.0, [2.0], np.array([[2.0]]), np.float32(2.0)):
        pendulum.set_state([np.pi / 2, 0.0])
        outs.append(pendulum.step(action)[0])
    for o in outs[1:]:
        np.testing.assert_array_equal(o, outs[0])
    pendulum.set_state([np.pi / 2, 0.0])
    assert not np.allclose(pendulum.step([0.0])[0], outs[0])  # the torque was applied


@pytest.mark.parametrize("shape", [(7,), (4,), (2,), (5, 2), ()])
def test_pendulum_state_from_observation_refuses_a_wrong_last_dimension(pendulum, shape):
    """(2,) used to raise IndexError, (4,) and (7,) to return a state from the first three."""
    with pytest.raises(ValueError, match=rf"^obs must have shape \(\.\.\., 3\).*got "
                                         rf"{re_shape(shape)}$"):
        pendulum.state_from_observation(np.zeros(shape))
    with pytest.raises(TypeError, match=r"^obs must be an array of numbers"):
        pendulum.state_from_observation("abc")


def test_pendulum_state_from_observation_inverts_the_observation(pendulum):
    states = np.array([[np.pi / 2, 0.3], [-2.5, -1.0], [0.0, 6.0]])
    obs = np.stack([observation_of(*x) for x in states])
    np.testing.assert_allclose(pendulum.state_from_observation(obs), states, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# SUPERball: state_from_observation and constructor arguments
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def superball():
    from gpslab.envs.superball import SuperballEnv

    return SuperballEnv(obs="full_state", horizon=5)


def test_superball_state_from_observation_checks_the_last_dimension(superball):
    n = superball.state_dim
    with pytest.raises(ValueError, match=rf"^observation must have shape \(\.\.\., {n}\), got "
                                         rf"\({n + 1},\)"):
        superball.state_from_observation(np.zeros(n + 1))
    with pytest.raises(TypeError, match=r"^observation must be an array of numbers"):
        superball.state_from_observation("abc")
    x = superball.get_state()
    np.testing.assert_array_equal(superball.state_from_observation(x[None]), x[None])


def test_superball_arguments_given_as_words_are_named():
    from gpslab.envs.superball import SuperballEnv

    # heading used to give numpy's "could not convert string to float: 'abc'"
    with pytest.raises(ValueError, match=r"^heading must be an angle"):
        SuperballEnv(heading="abc")
    with pytest.raises(ValueError, match=r"^params\.rod_mass must be a number, got 'abc'"):
        SuperballEnv(params={"rod_mass": "abc"})
    with pytest.raises(ValueError, match=r"^params\.rest_length_range must be \(min, max\)"):
        SuperballEnv(params={"rest_length_range": "ab"})


# ---------------------------------------------------------------------------------------------
# Numeric settings given as words: the key is named
# ---------------------------------------------------------------------------------------------
def test_horizon_given_as_a_word_is_named():
    with pytest.raises(ValueError, match=r"^horizon must be an integer >= 1, got 'abc'$"):
        check_horizon("horizon", "abc")  # was: could not convert string to float: 'abc'
    for bad in (None, float("inf"), float("nan"), 2.5, 0, True):
        with pytest.raises(ValueError, match=r"^N must be an integer >= 1"):
            check_horizon("N", bad)
    assert check_horizon("N", 7.0) == 7


def test_custom_behavior_speed_given_as_a_word_is_named():
    """Used to say 'goal must be array-like of numbers, got tuple' (speed becomes the goal)."""
    with pytest.raises(TypeError, match=r"^speed must be a number, got 'abc'"):
        gymnasium.make("gpslab/Pendulum-custom-behavior-v0", speed="abc")


@pytest.mark.parametrize("experiment,override,key", [
    ("track_state_final", "env.kwargs.horizon=abc", "env.kwargs.horizon"),
    ("custom_behavior", "env.kwargs.speed=abc", "env.kwargs.speed"),
    ("superball", "env.kwargs.heading=abc", "env.kwargs.heading"),
])
def test_gps_train_env_kwargs_given_as_words_name_the_key(experiment, override, key):
    """gps-train's make_env, on the composed config (what `gps-train <override>` builds)."""
    from gpslab.algos.config import ConfigError, make_env

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}", override])
    with pytest.raises(ConfigError) as info:
        make_env(cfg)
    msg = str(info.value)
    assert msg.startswith(f"{key} rejected by ")
    assert "could not convert" not in msg


def test_gps_train_prints_one_line_naming_the_key(tmp_path):
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train", "env.kwargs.horizon=abc",
                          f"hydra.run.dir={tmp_path}", "verbose=0"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    lines = [ln for ln in (res.stderr + res.stdout).splitlines() if "config error" in ln]
    assert lines == ["gps-train: config error: env.kwargs.horizon rejected by "
                     "gpslab/Pendulum-track-state-v0: horizon must be an integer >= 1, got 'abc'"]
