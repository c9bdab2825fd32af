"""Envs gpslab did not write, from config: ``env.kind`` gymnasium / dm_control / mjcf, the
simulator they carry, the model-file env ``gpslab/MJCF-v0``, and one small ``gps-train`` run
per kind whose return a random policy does not reach."""

import json
import subprocess
import sys

import gymnasium
import mujoco
import numpy as np
import pytest

import gpslab  # noqa: F401  (registers gpslab/MJCF-v0)
from gpslab.adapters.configured import PlanningEnv, make_planning_env
from gpslab.simulator import as_simulator

#: a free-floating puck pushed in x and y by two motors on its centre site (no gravity)
PUCK = """
<mujoco>
  <option timestep="0.01" gravity="0 0 0"/>
  <worldbody>
    <body name="puck">
      <freejoint name="root"/>
      <geom type="sphere" size="0.1" mass="1"/>
      <site name="centre"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="push_x" site="centre" gear="1 0 0 0 0 0" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="push_y" site="centre" gear="0 1 0 0 0 0" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""
PUCK_COST = [{"term": "site_pos", "site": "centre", "target": [1.0, 0.5, 0.0], "weight": 1.0},
             {"term": "qvel", "joint": "root", "weight": 0.05},
             {"term": "ctrl", "weight": 0.01}]


@pytest.fixture
def puck_xml(tmp_path):
    path = tmp_path / "puck.xml"
    path.write_text(PUCK)
    return path


def test_a_planning_env_carries_its_simulator_through_wrappers():
    env = make_planning_env("gymnasium", "InvertedPendulum-v5")
    assert isinstance(env, PlanningEnv)
    sim = env.planning_simulator
    assert sim.adapter_id == "InvertedPendulum-v5"  # the registered recipe's smooth cost
    outer = gymnasium.wrappers.RecordEpisodeStatistics(env)
    assert as_simulator(outer) is sim and as_simulator(env) is sim
    # the simulator's state is the env's own physics
    env.reset(seed=3)
    np.testing.assert_array_equal(sim.get_state()[:2], env.unwrapped.data.qpos)


def test_cost_terms_are_checked_against_the_model_before_any_work():
    env = make_planning_env("gymnasium", "InvertedPendulum-v5",
                            cost=[{"term": "qpos", "joint": "hinge", "norm": "cosine"}])
    cost = env.planning_simulator.cost
    x = np.zeros((1, 4))
    x[0, 1] = 0.3
    assert cost.running(x, np.zeros((1, 1)), np.zeros(1))[0] == pytest.approx(1 - np.cos(0.3))
    with pytest.raises(ValueError, match=r"no joint 'hinj'.*'slider', 'hinge'"):
        make_planning_env("gymnasium", "InvertedPendulum-v5",
                          cost=[{"term": "qpos", "joint": "hinj"}])


def test_kind_errors_name_the_problem():
    with pytest.raises(ValueError, match="env.kind"):
        make_planning_env("bullet", "x")
    with pytest.raises(ValueError, match="not a registered Gymnasium id.*HalfCheetah-v5"):
        make_planning_env("gymnasium", "HalfCheetah-v9")
    with pytest.raises(ValueError, match="dm_control/<domain>-<task>-v0"):
        make_planning_env("dm_control", "cartpole-swingup")
    with pytest.raises(ValueError, match="not a MuJoCo env"):
        make_planning_env("gymnasium", "MountainCarContinuous-v0")
    with pytest.raises(ValueError, match="env.xml"):
        make_planning_env("mjcf")


def test_mjcf_env_observes_its_state_and_rewards_minus_its_cost(puck_xml):
    env = gymnasium.make("gpslab/MJCF-v0", xml=str(puck_xml), control_period=0.05,
                         cost=PUCK_COST, max_episode_steps=7)
    inner = env.unwrapped
    assert inner.frame_skip == 5 and inner.dt == pytest.approx(0.05)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (13,)  # free joint: 7 qpos + 6 qvel
    a = np.array([0.5, -2.0])  # the second beyond its range: MuJoCo clamps it, the cost too
    obs2, r, term, trunc, _ = env.step(a)
    assert r == pytest.approx(-(0.5 * (1.0 + 0.25) + 0.005 * (0.25 + 1.0)))
    assert obs2[0] > 0 and obs2[1] < 0  # pushed along +x, -y
    data = mujoco.MjData(inner.model)
    mujoco.mj_setState(inner.model, data, obs2, mujoco.mjtState.mjSTATE_PHYSICS.value)
    np.testing.assert_array_equal(data.qpos, inner.data.qpos)
    steps = 1
    while not (term or trunc):
        _, _, term, trunc, _ = env.step(np.zeros(2))
        steps += 1
    assert trunc and steps == 7
    start = np.zeros(13)
    start[3] = 1.0
    start[0] = 0.4
    obs, _ = env.reset(options={"state": start})
    np.testing.assert_array_equal(obs, start)


def test_mjcf_env_refusals(puck_xml, tmp_path):
    make = lambda **kw: gymnasium.make("gpslab/MJCF-v0", **kw)  # noqa: E731
    with pytest.raises(ValueError, match="is not a file"):
        make(xml=str(tmp_path / "missing.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='nope'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="does not compile"):
        make(xml=str(bad))
    with pytest.raises(ValueError, match="whole number"):
        make(xml=str(puck_xml), control_period=0.015)
    with pytest.raises(ValueError, match="keyframe 'home'"):
        make(xml=str(puck_xml), keyframe="home")
    with pytest.raises(ValueError, match="no site 'center'"):
        make(xml=str(puck_xml), cost=[{"term": "site_pos", "site": "center"}])
    env = make(xml=str(puck_xml))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0]))


def _gps_train(tmp_path, *overrides, timeout=600):
    run_dir = tmp_path / "run"
    # returns.seed: starts of their own (the documented results use the experiments' seeds)
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train", f"hydra.run.dir={run_dir}",
                          "verbose=0", "output.plots=false", "returns.seed=7100", *overrides],
                         capture_output=True,
                         text=True, timeout=timeout, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads((run_dir / "summary.json").read_text())


def _random_returns(env, episodes: int, seed: int) -> list[float]:
    env.action_space.seed(seed)
    out = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        ret, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret, done = ret + r, term or trunc
        out.append(ret)
    return out


@pytest.mark.slow
def test_gps_train_plans_on_a_gymnasium_mujoco_env_from_cost_terms(tmp_path):
    """InvertedPendulum-v5 for 100 steps with a YAML cost and the sampling planner: the pole
    stays up (the env's survival reward, 100), where random actions drop it."""
    cost = ("[{term: qpos, joint: hinge, weight: 1.0}, {term: qpos, joint: slider, weight: 0.01},"
            " {term: qvel, joint: [slider, hinge], weight: 0.001}, {term: ctrl, weight: 0.001}]")
    s = _gps_train(tmp_path, "experiment=plan", "env.id=InvertedPendulum-v5",
                   "env.max_episode_steps=100", f"env.cost={cost}", "algo.planner=sampling",
                   "algo.window=15", "algo.iterations_per_step=1", "returns.episodes=2")
    assert s["planner"] == "sampling" and s["control_steps"] >= 200
    assert s["held_out_return_mean"] == 100.0
    env = gymnasium.make("InvertedPendulum-v5", max_episode_steps=100)
    assert max(_random_returns(env, 5, 123)) < 50


@pytest.mark.slow
def test_gps_train_plans_on_a_dm_control_task(tmp_path):
    """dm_control cartpole/swingup for 300 steps (3 s) from the hanging pole: the sampling
    planner swings it up, random actions never do (the reward is near 0 while it hangs)."""
    cost = ("[{term: qpos, joint: hinge_1, norm: cosine, weight: 1.0},"
            " {term: qpos, joint: slider, weight: 0.4}, {term: qvel, joint: hinge_1, weight: 0.01},"
            " {term: ctrl, weight: 0.02}]")
    s = _gps_train(tmp_path, "experiment=plan", "env=dm_control",
                   "env.id=dm_control/cartpole-swingup-v0", "env.max_episode_steps=300",
                   f"env.cost={cost}", "algo.planner=sampling", "algo.window=80",
                   "algo.sampling.samples=12", "algo.sampling.noise=0.25", "algo.sampling.knots=6",
                   "returns.episodes=1")
    assert s["held_out_return_mean"] > 100
    import shimmy  # noqa: F401

    env = gymnasium.make("dm_control/cartpole-swingup-v0", max_episode_steps=300)
    assert max(_random_returns(env, 3, 7)) < 40


@pytest.mark.slow
def test_gps_train_plans_on_a_model_file_with_a_free_joint(puck_xml, tmp_path):
    """A free-floating puck (free joint: no state differences, so only the sampling planner)
    pushed to a target from a model file: MPC's return beats random pushes by far; iLQR is
    refused with the adapter's message."""
    cost = ("{terms: [{term: site_pos, site: centre, target: [1.0, 0.5, 0.0]},"
            " {term: qvel, joint: root, weight: 0.05}, {term: ctrl, weight: 0.01}]}")
    common = ["experiment=plan", "env=mjcf", f"env.xml={puck_xml}",
              "env.kwargs.control_period=0.05", "env.max_episode_steps=60", f"env.cost={cost}"]
    s = _gps_train(tmp_path, *common, "algo.planner=sampling", "algo.window=20",
                   "returns.episodes=2")
    env = gymnasium.make("gpslab/MJCF-v0", xml=str(puck_xml), control_period=0.05,
                         cost=PUCK_COST, max_episode_steps=60)
    random_best = max(_random_returns(env, 5, 11))
    assert random_best < -20 and s["held_out_return_mean"] > random_best / 2
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *common,
                          f"hydra.run.dir={tmp_path / 'ilqr'}"], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert res.returncode == 2 and "free or ball joints" in res.stderr


def test_rolling_evaluation_drives_a_planner_through_the_simulator_state():
    """SUPERball's observation is not its state: ``roll`` gives a planner (MPC, sampling) the
    simulator state through ``predict_state`` (``predict`` would refuse the observation)."""
    from gpslab.algos.mpc import MPC
    from gpslab.reports.rolling import roll

    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=5)
    model = MPC(env, planner="sampling", window=2, seed=0,
                sampling={"samples": 2, "knots": 2})
    with pytest.raises(ValueError, match="cannot be inverted"):
        model.predict(env.reset(seed=0)[0])
    row = roll(env, model, seconds=0.3, options={"face": 3})
    assert row["start_face"] == 3 and row["stable"] and model.summary()["control_steps"] == 3
