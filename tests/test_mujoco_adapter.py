"""MujocoAdapter: batched transitions through mujoco.rollout on a private data pool equal the
real env's own step (dm_control, dm_control through shimmy, Gymnasium MujocoEnv), never touch
the env's episode, and refuse what they cannot reproduce."""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np
import pytest

from gpslab.adapters import MujocoAdapter, make_adapter
from gpslab.adapters.recipes import dm_pendulum_reward
from gpslab.simulator import as_simulator


def _dm_swingup(seed=0):
    from dm_control import suite

    return suite.load("pendulum", "swingup", task_kwargs={"random": seed})


def _reference_step(env_step, set_state, get_state, x, u):
    """The env's own step from state x: the reference the adapter must reproduce."""
    set_state(x)
    env_step(u)
    return get_state()


def test_dm_control_step_state_equals_the_envs_step_past_its_episode_length():
    env = _dm_swingup()
    env.reset()
    sim = MujocoAdapter(env, reward=dm_pendulum_reward)
    assert as_simulator(sim) is sim
    assert (sim.state_dim, sim.action_dim, sim.dt, sim.n_substeps) == (2, 1, 0.02, 1)
    assert sim.horizon == 1000 and sim.angle_dims.tolist() == [0]
    before, count = sim.get_state(), env._step_count
    rng = np.random.default_rng(7)
    B = 1200  # more rows than dm_control's 1000-step episode
    x = np.column_stack([rng.uniform(-7.0, 7.0, B), rng.uniform(-8.0, 8.0, B)])
    u = rng.uniform(-1.5, 1.5, (B, 1))  # beyond the [-1, 1] limits too
    y = sim.step_state(x, u)
    # and more separate calls than the episode is long, each one row
    singles = np.array([sim.step_state(x[i], u[i]) for i in range(1001)])
    np.testing.assert_array_equal(singles, y[:1001])
    # the env's own state and episode were never touched
    np.testing.assert_array_equal(sim.get_state(), before)
    assert env._step_count == count
    # reference: dm_control's own (legacy) step from the same state, through set_state
    # (which calls mj_forward) and the env's step
    for i in list(range(0, B, 40)) + [999, 1000, 1001, B - 1]:
        ref = _reference_step(env.step, sim.set_state, sim.get_state, x[i], u[i])
        np.testing.assert_allclose(y[i], ref, rtol=0, atol=1e-10)


def test_dm_control_set_state_without_forward_is_the_trap_the_adapter_avoids():
    env = _dm_swingup(1)
    env.reset()
    sim = MujocoAdapter(env, reward=dm_pendulum_reward)
    physics = env.physics
    x, u = np.array([2.0, -3.0]), np.array([0.7])
    good = sim.step_state(x, u)
    physics.set_state(np.array([-1.0, 4.0]))
    physics.forward()
    physics.set_state(x)  # no forward: derived quantities of the previous state
    env.step(u)
    stale = np.r_[physics.data.qpos, physics.data.qvel]
    assert np.max(np.abs(stale - good)) > 1e-3  # the stale step is wrong ...
    sim.set_state(x)  # ... and the adapter's set_state (mj_forward) fixes it
    env.step(u)
    np.testing.assert_allclose(sim.get_state(), good, rtol=0, atol=1e-10)


def test_shimmy_wrapped_dm_control_and_its_task_reward():
    sim = make_adapter("dm_control/pendulum-swingup-v0")
    env = sim.env
    obs, _ = env.reset(seed=3)
    np.testing.assert_allclose(sim.state_from_observation(obs), sim.get_state(), atol=1e-12)
    # transitions through shimmy's step (the Gymnasium API) equal the adapter's
    rng = np.random.default_rng(4)
    x = np.column_stack([rng.uniform(-4, 4, 30), rng.uniform(-6, 6, 30)])
    u = rng.uniform(-1, 1, (30, 1))
    y = sim.step_state(x, u)
    for xi, ui, yi in zip(x, u, y):
        np.testing.assert_allclose(_reference_step(env.step, sim.set_state, sim.get_state, xi, ui),
                                   yi, rtol=0, atol=1e-10)
    env.reset(seed=3)
    # the default cost: the task's own reward of the state (dm_control rewards the state
    # after a step), checked against the rewards the env itself returns
    plain = MujocoAdapter(env)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-1.0, 1.0)])
        u = rng.uniform(-1.0, 1.0, 1)
        sim.set_state(x)
        _, r, *_ = env.step(u)
        x1 = sim.step_state(x, u)
        assert plain.cost.running(x1[None], u[None], np.zeros(1))[0] == -r
        assert plain.cost.terminal(x1[None])[0] == -r


def test_gymnasium_mujoco_step_state_equals_the_envs_step_and_keeps_its_episode():
    env = gymnasium.make("InvertedPendulum-v5")
    env.reset(seed=0)
    sim = MujocoAdapter(env)
    assert (sim.state_dim, sim.action_dim, sim.n_substeps, sim.dt) == (4, 1, 2, 0.04)
    assert sim.observation_is_state and sim.angle_dims.size == 0  # limited hinge: no wrap
    np.testing.assert_array_equal(sim.action_low, [-3.0])
    rng = np.random.default_rng(1)
    B = 400  # states beyond the slider's [-1, 1] and the hinge's 90 degrees: limits active
    x = np.column_stack([rng.uniform(-1.2, 1.2, B), rng.uniform(-1.7, 1.7, B),
                         rng.uniform(-3, 3, B), rng.uniform(-3, 3, B)])
    u = rng.uniform(-4.0, 4.0, (B, 1))
    before = sim.get_state()
    y = sim.step_state(x, u)
    np.testing.assert_array_equal(sim.get_state(), before)
    for i in range(0, B, 8):
        ref = _reference_step(env.unwrapped.step, sim.set_state, sim.get_state, x[i], u[i])
        np.testing.assert_allclose(y[i], ref, rtol=0, atol=1e-10)
    # planning did not advance the episode: the env still truncates at exactly 1000 steps
    env.reset(seed=0)
    sim.step_state(np.repeat(sim.get_state()[None], 1500, axis=0), np.zeros((1500, 1)))
    steps = 0
    while True:
        steps += 1
        sim.step_state(sim.get_state(), np.zeros(1))
        *_, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        if truncated:
            break
        sim.set_state(np.zeros(4))  # keep the pole up (termination is not what is tested)
    assert steps == 1000
    # the task reward through the env's own step: 1 while the pole is within 0.2 rad
    plain = MujocoAdapter(env)
    for xi, ui in zip(x[:10], u[:10]):
        sim.set_state(xi)
        _, r, *_ = env.unwrapped.step(ui)
        assert plain.cost.running(xi[None], ui[None], np.zeros(1))[0] == -r


def test_thread_pool_gives_the_same_transitions():
    env = gymnasium.make("InvertedPendulum-v5")
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    x = rng.normal(0, 0.3, (300, 4))
    u = rng.uniform(-3, 3, (300, 1))
    one = MujocoAdapter(env).step_state(x, u)
    two = MujocoAdapter(env, nthread=2).step_state(x, u)
    np.testing.assert_array_equal(one, two)


def test_diverged_rows_come_back_nan_not_silently_reset():
    env = _dm_swingup()
    env.reset()
    sim = MujocoAdapter(env, reward=dm_pendulum_reward)
    x = np.array([[0.1, 0.0], [0.2, 1e12], [np.nan, 0.0]])
    with np.errstate(invalid="ignore"):
        y = sim.step_state(x, np.zeros((3, 1)))
    assert np.all(np.isfinite(y[0])) and np.all(np.isnan(y[1:]))


def test_wrapped_angle_difference():
    env = _dm_swingup()
    env.reset()
    sim = MujocoAdapter(env, reward=dm_pendulum_reward)
    d = sim.state_difference(np.array([np.pi - 0.1, 1.0]), np.array([-np.pi + 0.1, 0.5]))
    np.testing.assert_allclose(d, [-0.2, 0.5], atol=1e-12)


def test_refusals_name_the_problem():
    with pytest.raises(TypeError, match="MujocoEnv"):
        MujocoAdapter(gymnasium.make("Pendulum-v1"))
    ant = MujocoAdapter(gymnasium.make("Ant-v5"))  # free joint: steps, but has no difference
    assert "free or ball" in ant.difference_error
    with pytest.raises(ValueError, match="free or ball"):
        ant.state_difference(ant.get_state(), ant.get_state())
    from gpslab.algos import ILQR

    with pytest.raises(ValueError, match="ILQR: joints .* free or ball"):
        ILQR(ant, horizon=5)
    env = gymnasium.make("InvertedPendulum-v5")
    with pytest.raises(ValueError, match="nthread"):
        MujocoAdapter(env, nthread=-1)
    with pytest.raises(ValueError, match="cost or reward"):
        MujocoAdapter(env, reward=dm_pendulum_reward, cost=object())
    with pytest.raises(ValueError, match="shape"):
        MujocoAdapter(env).set_state(np.zeros(3))
    with pytest.raises(ValueError, match="columns"):
        MujocoAdapter(env).step_state(np.zeros((2, 3)), np.zeros((2, 1)))


def test_dm_control_task_with_its_own_before_step_is_refused():
    from dm_control.suite import pendulum

    env = _dm_swingup()

    class Scaled(pendulum.SwingUp):
        def before_step(self, action, physics):
            super().before_step(2.0 * np.asarray(action), physics)

    env._task = Scaled(random=0)
    with pytest.raises(ValueError, match="before_step"):
        MujocoAdapter(env, reward=dm_pendulum_reward)


def test_model_state_is_mujocos_physics_state():
    env = gymnasium.make("InvertedPendulum-v5")
    env.reset(seed=5)
    sim = MujocoAdapter(env)
    u = env.unwrapped
    np.testing.assert_array_equal(sim.get_state(), np.r_[u.data.qpos, u.data.qvel])
    assert sim.state_dim == mujoco.mj_stateSize(u.model, mujoco.mjtState.mjSTATE_PHYSICS)


@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "Ant-v5"])
def test_one_call_rollout_equals_stepping_and_is_counted(env_id):
    """``rollout`` (one mujoco.rollout call for a batch of control sequences) gives the states
    of stepping the same controls one period at a time (to the constraint solver's warm start,
    which a multi-step rollout carries and a physics state does not), free joints included, and
    the sampler's batched open loop goes through it, counted once per transition."""
    from gpslab.sampling import open_loop
    from gpslab.simulator import counted

    env = gymnasium.make(env_id)
    env.reset(seed=3)
    sim = MujocoAdapter(env, reward=lambda x, u: -np.sum(u ** 2, axis=1))
    rng = np.random.default_rng(0)
    R, T = 6, 15
    x0 = sim.get_state()
    U = rng.uniform(-1.5, 1.5, (R, T, sim.action_dim))  # beyond the limits: clipped
    X = sim.rollout(np.repeat(x0[None], R, 0), U)
    xs, rows = np.repeat(x0[None], R, 0), [np.repeat(x0[None], R, 0)]
    for t in range(T):
        xs = sim.step_state(xs, U[:, t])
        rows.append(xs)
    np.testing.assert_allclose(X, np.stack(rows, 1), atol=1e-8)
    assert np.abs(X[:, -1] - X[:, 0]).max() > 1e-2  # the controls moved the model
    c = counted(sim)
    run = open_loop(c, x0, U, cost=True)
    assert c.num_transitions == R * T == run.transitions
    np.testing.assert_array_equal(run.x[:, 0], X)
    np.testing.assert_allclose(run.cost[:, 0], np.sum(np.clip(U, -1, 1) ** 2, axis=(1, 2)))


def test_rollout_marks_a_diverged_row():
    env = gymnasium.make("InvertedPendulum-v5")
    env.reset(seed=0)
    sim = MujocoAdapter(env, reward=lambda x, u: -np.sum(x ** 2, axis=1))
    x0 = np.repeat(sim.get_state()[None], 3, 0)
    x0[1, 3] = 1e12  # beyond mjMAXVAL: MuJoCo resets this row
    x0[2, 0] = np.nan
    X = sim.rollout(x0, np.zeros((3, 4, 1)))
    assert np.isfinite(X[0]).all()
    assert np.isnan(X[1, 1:]).all() and np.isnan(X[2]).all()
