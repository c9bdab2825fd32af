"""ILQR through the env's own maps and an honest transition count, on the pendulum and on
SUPERball (observations that are not states, actions that are not controls)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import count_rows  # noqa: E402  (tests/ is on sys.path)

import gpslab  # noqa: E402,F401
from gpslab.algos import ILQR  # noqa: E402

SB = "gpslab/SUPERball-MJCF-v0"
T_SB = 4  # 0.4 s: short enough for a test, long enough for the controls to matter


@pytest.fixture(scope="module")
def superball_model():
    env = gymnasium.make(SB, obs="full_state", horizon=T_SB, nthread=2)
    seen = count_rows(env.unwrapped)
    model = ILQR(env, init="zeros", seed=3, max_iter=2, derivatives="fd").learn()
    return env, model, seen


@pytest.mark.slow
def test_superball_predict_reproduces_the_plan(superball_model):
    env, model, _ = superball_model
    sim = env.unwrapped
    assert model.cost < model.cost_init  # the plan moved, so replaying it checks something
    obs, info = env.reset(seed=3)
    np.testing.assert_array_equal(info["state"], model.x0)
    state, xs, actions = None, [sim.get_state()], []
    for _ in range(T_SB):
        action, state = model.predict(obs, state=state)
        assert action.shape == (sim.action_dim,) and np.all(np.abs(action) <= 1.0)
        actions.append(action)
        obs, _, _, _, _ = env.step(action)
        xs.append(sim.get_state())
    # the env executes the planned rest lengths (actions are the control_to_action map of the
    # controls; a 0.6 m rest length is no longer executed as 0.92 m)
    u_executed = sim.action_to_control(np.array(actions, dtype=float))
    np.testing.assert_allclose(u_executed, model.u_bar, atol=1e-5)  # float32 actions
    np.testing.assert_allclose(np.array(xs), model.x_bar, atol=1e-4)


@pytest.mark.slow
def test_superball_evaluate_policy_gets_the_planned_return(superball_model):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    env, model, _ = superball_model
    venv = DummyVecEnv([lambda: env])
    venv.seed(3)  # the next reset gives ILQR's x0
    mean, _ = evaluate_policy(model, venv, n_eval_episodes=1, deterministic=True)
    # reward = -running cost and no terminal cost: the return is minus the planned cost
    assert mean == pytest.approx(-model.cost, rel=1e-4, abs=1e-6)


@pytest.mark.slow
def test_superball_observations_that_are_not_states_are_refused():
    env = gymnasium.make(SB, horizon=T_SB, nthread=2)  # obs="state": centred rod ends
    model = ILQR(env, init="zeros", seed=0, max_iter=1, derivatives="env")
    obs, info = env.reset(seed=0)
    assert obs.shape == info["state"].shape  # same size, yet not the state
    with pytest.raises(ValueError, match="full_state"):
        model.predict(obs)
    # the documented way for closed-loop use: the state from info
    action, _ = model.predict_state(info["state"])
    np.testing.assert_allclose(env.unwrapped.action_to_control(action.astype(float)),
                               model.u_bar[0], atol=1e-5)


@pytest.mark.slow
def test_superball_fd_num_timesteps_is_an_independent_count(superball_model):
    _, model, seen = superball_model
    assert model.num_timesteps == seen.rows_evaluated > 0


def test_superball_env_jacobians_are_counted_as_simulation():
    env = gymnasium.make(SB, horizon=2, nthread=1)
    model = ILQR(env, init="zeros", seed=0, max_iter=1, derivatives="env")
    rollouts = model.num_timesteps  # the initial rollout
    assert rollouts == 2
    model.learn(reset_num_timesteps=False)
    assert model.history[1]["accepted"]
    # Jacobians at 2 steps, jacobian_transitions control periods each, along the initial and
    # (for the final gains) the accepted trajectory, plus the line search's rollouts (10 alphas
    # x 2 steps through step_state)
    jac = 2 * env.unwrapped.jacobian_transitions
    assert model.num_timesteps == rollouts + 2 * jac + 10 * 2


@pytest.mark.parametrize("derivatives", ["fd", "env"])
def test_pendulum_num_timesteps_is_an_independent_count(derivatives):
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only", horizon=137,
                         max_torque=5.0)
    seen = count_rows(env.unwrapped)
    model = ILQR(env, init="zeros", seed=0, derivatives=derivatives, native=False,
                 second_order=True).learn()
    assert model.converged
    assert model.num_timesteps == seen.rows_evaluated > 0
    assert model.history[-1]["num_timesteps"] <= model.num_timesteps
