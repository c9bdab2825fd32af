"""MPC (receding-horizon iLQR): it beats full-horizon iLQR from a bad start, holds where
iLQR from zeros falls, counts the transitions the simulator really makes, keeps its settings
through files loaded in a fresh process, and refuses bad options by name."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

import gpslab  # noqa: F401  (registers the gpslab/ ids)
from gpslab.adapters import SimulatorAdapter, make_adapter
from gpslab.adapters.recipes import pendulum_v1_reward
from gpslab.algos import ILQR, MPC, MPCSettings


def episode(env, model, *, seed=None, options=None, steps=None):
    """Closed loop through predict and the env's own step; the return and the states seen."""
    obs, info = env.reset(seed=seed, options=options)
    state, start, ret, k, actions = None, True, 0.0, 0, []
    while True:
        action, state = model.predict(obs, state=state, episode_start=np.array([start]))
        start = False
        actions.append(np.asarray(action, dtype=float))
        obs, r, terminated, truncated, info = env.step(action)
        ret += float(r)
        k += 1
        if terminated or truncated or (steps is not None and k >= steps):
            return ret, k, np.array(actions)


def track_state_env(**kw):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="intermediate", horizon=240,
                          max_torque=5.0, **kw)


def test_mpc_beats_full_horizon_ilqr_from_zeros_on_the_pendulum_task():
    env = track_state_env()
    full = ILQR(env, init="zeros", seed=0).learn()  # a local optimum from zero controls
    mpc = MPC(env, horizon=40, iterations_per_step=2, seed=0)
    ret, steps, _ = episode(env, mpc, seed=0)
    assert steps == 240
    # the env's own rewards (reward = -cost) score MPC's closed loop; iLQR's J is the same sum
    assert -ret < 0.7 * full.cost
    x_end = env.unwrapped.get_state()
    d = env.unwrapped.state_difference(x_end, env.unwrapped.goal)
    assert abs(d[0]) < 0.05 and abs(d[1]) < 0.2
    s = mpc.summary()
    assert s["control_steps"] == 240 and s["env_steps"] == mpc.num_timesteps > 0


def pendulum_v1(horizon=None):
    sim = make_adapter("Pendulum-v1")
    return sim.env, sim


def test_near_upright_mpc_with_lqr_start_holds_where_ilqr_from_zeros_falls():
    env, sim = pendulum_v1()
    x0 = np.array([0.15, 0.2])  # 9 degrees off upright (theta = 0 is upright in Pendulum-v1)
    steps = 60
    ilqr = ILQR(sim, horizon=steps, x0=x0, init="zeros", max_iter=30).learn()
    assert -ilqr.cost < -50  # it lets the pole fall and swing round
    mpc = MPC(sim, horizon=30, iterations_per_step=2, terminal="lqr", lqr_start=True)
    sim.reset(seed=0)
    sim.set_state(x0)
    obs = env.unwrapped._get_obs()
    state, ret = None, 0.0
    for k in range(steps):
        action, state = mpc.predict(obs, state=state, episode_start=np.array([k == 0]))
        obs, r, *_ = env.step(action)
        ret += r
    assert ret > -2.0  # held: plain LQR's regime
    # the cost-to-go MPC charges at the window's end is the DARE solution of Pendulum-v1's
    # linearisation at upright (analytic Jacobians here, finite differences inside MPC)
    import scipy.linalg

    dt, g, l, m = 0.05, 10.0, 1.0, 1.0
    a, b = 3 * g / (2 * l), 3.0 / (m * l * l)  # theta_dd = a sin(theta) + b u
    A = np.array([[1 + a * dt * dt, dt], [a * dt, 1.0]])  # semi-implicit Euler
    B = np.array([[b * dt * dt], [b * dt]])
    P = scipy.linalg.solve_discrete_are(A, B, np.diag([1.0, 0.1]), np.array([[0.001]]))
    np.testing.assert_allclose(mpc.P, P, rtol=1e-4)


def test_transitions_are_counted_where_the_simulator_steps(step_state_counter):
    env, sim = pendulum_v1()
    mpc = MPC(sim, horizon=20, iterations_per_step=2, terminal="lqr", lqr_start=True)
    step_state_counter(sim)  # from here: an independent count of the rows simulated
    n0 = mpc.num_timesteps
    episode(env, mpc, seed=3, steps=15)
    assert mpc.num_timesteps - n0 == sim.rows_evaluated > 0
    assert sum(mpc.step_transitions) == sim.rows_evaluated
    assert len(mpc.step_ms) == 15


def test_warm_start_carries_the_plan_across_steps():
    # one iteration per step: from the shifted plan the iterations add up over the episode,
    # from zeros every step they never get the pole up
    env, sim = pendulum_v1()
    returns = {}
    for warm in (True, False):
        mpc = MPC(sim, horizon=30, iterations_per_step=1, first_iterations=3, warm_start=warm)
        returns[warm] = episode(env, mpc, seed=5)[0]
    assert returns[True] > -200 and returns[False] < -500


def test_time_budget_stops_after_the_first_iteration():
    env = track_state_env()
    free = MPC(env, horizon=40, iterations_per_step=3)
    tight = MPC(env, horizon=40, iterations_per_step=3, time_budget_ms=1e-6)
    episode(env, free, seed=0, steps=5)
    episode(env, tight, seed=0, steps=5)
    assert free.step_iterations[0] > 1
    assert tight.step_iterations == [1] * 5


def test_same_seed_same_actions():
    env, sim = pendulum_v1()
    runs = [episode(env, MPC(sim, horizon=20, terminal="lqr", lqr_start=True, seed=0),
                    seed=11, steps=20)[2] for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.slow
def test_inverted_pendulum_v5_holds_upright():
    sim = make_adapter("InvertedPendulum-v5")
    mpc = MPC(sim, horizon=15, iterations_per_step=1, first_iterations=5)
    for seed in (21, 22):
        ret, steps, _ = episode(sim.env, mpc, seed=seed, steps=150)
        assert (ret, steps) == (150.0, 150)  # reward 1 per step, never terminated


def _fresh_process(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_save_load_in_a_fresh_process(tmp_path):
    # a gpslab env (re-made from its id) and an adapter-planned one (re-made by its recipe)
    env = track_state_env()
    mpc = MPC(env, horizon=30, iterations_per_step=1, init="constant", init_value=1.5,
              ilqr={"armijo": 0.0})
    acts = episode(env, mpc, seed=0, steps=10)[2]
    path = mpc.save(tmp_path / "mpc_pendulum")
    penv, psim = pendulum_v1()
    pmpc = MPC(psim, horizon=20, terminal="lqr", lqr_start=True)
    pacts = episode(penv, pmpc, seed=4, steps=10)[2]
    ppath = pmpc.save(tmp_path / "mpc_pendulum_v1")
    got = _fresh_process(f"""
import json, numpy as np
from gpslab.algos import MPC
out = {{}}
for key, path, seed in (("gp", {str(path)!r}, 0), ("v1", {str(ppath)!r}, 4)):
    m = MPC.load(path)
    env = m.env
    obs, _ = env.reset(seed=seed)
    state, acts = None, []
    for k in range(10):
        a, state = m.predict(obs, state=state, episode_start=np.array([k == 0]))
        acts.append(np.asarray(a, dtype=float).tolist())
        obs, *_ = env.step(a)
    out[key] = dict(acts=acts, settings=m.settings.to_dict())
print(json.dumps(out))
""")
    np.testing.assert_array_equal(np.array(got["gp"]["acts"]), acts)
    np.testing.assert_array_equal(np.array(got["v1"]["acts"]), pacts)
    assert got["gp"]["settings"] == json.loads(json.dumps(mpc.settings.to_dict()))
    assert got["gp"]["settings"]["ilqr"]["armijo"] == 0.0
    assert got["v1"]["settings"]["terminal"] == "lqr"


def test_loaded_without_any_env_says_env_is_needed(tmp_path):
    env, sim = pendulum_v1()
    custom = SimulatorAdapter(env, get_state=sim.get_state, set_state=sim.set_state,
                              reward=pendulum_v1_reward, angle_dims=[0])  # not registered
    path = MPC(custom, horizon=10).save(tmp_path / "m")
    with pytest.warns(UserWarning, match="not a gpslab env id"):
        loaded = MPC.load(path)
    with pytest.raises(ValueError, match="env="):
        loaded.predict(np.zeros(3))
    again = MPC.load(path, env=custom)
    assert again.settings == MPC(custom, horizon=10).settings


def test_bad_options_raise_naming_the_option():
    env = track_state_env()
    for kwargs, name in (({"horizon": 0}, "horizon"), ({"iterations_per_step": 0},
                         "iterations_per_step"), ({"first_iterations": 1.5}, "first_iterations"),
                         ({"terminal": "value"}, "terminal"), ({"warm_start": "yes"}, "warm_start"),
                         ({"time_budget_ms": -1}, "time_budget_ms"), ({"goal": "up"}, "goal"),
                         ({"ilqr": {"max_iter": 5}}, "ilqr.max_iter"),
                         ({"ilqr": {"armijo": 1.0}}, "ilqr.armijo"),
                         ({"ilqr": {"bogus": 1}}, "ilqr.bogus"), ({"bogus": 1}, "bogus")):
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            MPC(env, **kwargs)
    with pytest.raises(ValueError, match="init"):
        MPC(env, init="random")
    with pytest.raises(ValueError, match=r"init must have shape \(H, m\)"):
        MPC(env, horizon=10, init=np.zeros((9, 1)))
    with pytest.raises(ValueError, match="goal must have shape"):
        MPC(env, terminal="lqr", goal=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not held"):
        MPC(env, terminal="lqr", goal=[np.pi / 2, 0.0])  # gravity moves it
    with pytest.raises(TypeError, match="make_adapter"):  # no registered adapter
        MPC(gymnasium.make("MountainCarContinuous-v0"))
    # armijo = 0 (accept any improvement, Tassa's default) is allowed, in ILQR as in MPC
    assert MPCSettings(ilqr={"armijo": 0}).ilqr["armijo"] == 0.0
    assert ILQR(env, horizon=240, max_iter=3, armijo=0.0).learn().settings.armijo == 0.0


def gps_train(*args):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", "verbose=0", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_cli_evaluates_mpc_and_a_saved_policy(tmp_path):
    # algo=mpc on a gps-train experiment, evaluated without training (window 30 of 100 steps)
    res = gps_train("experiment=track_state", "algo=mpc", "mode=eval", "eval.episodes=2",
                    "env.kwargs.horizon=100", "algo.horizon=30", "algo.iterations_per_step=1",
                    f"hydra.run.dir={tmp_path / 'mpc'}")
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((tmp_path / "mpc" / "summary.json").read_text())
    assert (s["mode"], s["algo"], s["episodes"], s["control_steps"]) == ("eval", "mpc", 2, 200)
    assert s["return_mean"] == pytest.approx(np.mean(s["returns"]))
    assert s["returns"][0] == s["returns"][1]  # deterministic env start, deterministic planner
    # a trained ILQR evaluated from its file gives the closed loop its training run reported
    res = gps_train("output.plots=false", f"hydra.run.dir={tmp_path / 'ilqr'}")
    assert res.returncode == 0, res.stderr[-3000:]
    trained = json.loads((tmp_path / "ilqr" / "summary.json").read_text())
    res = gps_train("mode=eval", f"eval.policy={trained['policy_path']}",
                    f"hydra.run.dir={tmp_path / 'eval'}")
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert s["return_mean"] == pytest.approx(-trained["closed_loop_cost"], rel=1e-9)
    # bad values fail before any work, naming the key
    for args, key in ((["mode=bogus"], "mode"), (["mode=eval", "eval.policy=missing.bin"],
                      "eval.policy"), (["mode=eval", "eval.episodes=0"], "eval.episodes"),
                      (["algo=mpc", "algo.ilqr.armijo=2"], "algo.ilqr.armijo")):
        res = gps_train(*args, f"hydra.run.dir={tmp_path / 'bad'}")
        assert res.returncode == 2 and key in res.stderr, (args, res.stderr[-2000:])


@pytest.mark.slow
def test_own_env_guide_recipes_run_and_reach_what_they_say(tmp_path, monkeypatch):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "own_env.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 3
    monkeypatch.chdir(tmp_path)
    checks = (lambda r: r > -130.0,  # Pendulum-v1 from seed 100: about -117
              lambda r: r == 100.0,  # InvertedPendulum-v5: upright at every one of 100 steps
              lambda r: r > 200.0)  # pendulum/swingup: upright after about 60 of 300 steps
    for code, ok in zip(blocks, checks):
        ns = {"__name__": "__doc_example__"}
        exec(compile(code, "docs/own_env.md", "exec"), ns)
        assert ok(ns["ret"]), ns["ret"]


def test_sb3_evaluate_policy_runs_mpc_and_gets_the_episode_return():
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="intermediate", horizon=80,
                         max_torque=5.0)
    mpc = MPC(env, horizon=30, iterations_per_step=1)
    ret = episode(env, mpc, seed=0)[0]  # the start is deterministic (start_noise = 0)
    with pytest.warns(UserWarning, match="Monitor"):
        mean, _ = evaluate_policy(mpc, mpc.get_env(), n_eval_episodes=1)
    # DummyVecEnv keeps each step's reward in a float32 buffer
    assert mean == pytest.approx(ret, rel=1e-6)


def test_mpc_plans_on_superball_through_predict_state():
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=5)
    obs, info = env.reset(seed=0)
    mpc = MPC(env, horizon=2, iterations_per_step=1, first_iterations=1)
    n0 = mpc.num_timesteps
    action, state = mpc.predict_state(info["state"], episode_start=np.array([True]))
    assert env.action_space.contains(action) and state.tolist() == [1]
    # its env-provided Jacobians simulate: they are counted with the rollouts
    assert mpc.num_timesteps - n0 == mpc.step_transitions[0] > 2 * 2
    with pytest.raises(ValueError, match="full_state"):  # its default obs is not the state
        mpc.predict(obs)


@pytest.mark.slow
def test_benchmark_and_returns_scripts_run(capsys):
    from gpslab.scripts import bench_mpc, mpc_returns

    # the benchmark checks adapter and Python step equal on the timed states, then prints
    assert bench_mpc.main(["--repeats", "1", "--steps", "3"]) == 0
    out = capsys.readouterr().out
    for name in ("dm_control/pendulum-swingup-v0", "InvertedPendulum-v5", "Pendulum-v1",
                 "gpslab/Pendulum-track-state-v0"):
        assert name in out
    assert out.count("x |") >= 4  # the ratio columns of the two MuJoCo rows
    # the returns script scores what the closed loop here scores
    res = mpc_returns.evaluate("Pendulum-v1", [7], max_steps=30,
                               config=dict(horizon=10, terminal="lqr", lqr_start=True))
    env, sim = pendulum_v1()
    ret = episode(env, MPC(sim, horizon=10, terminal="lqr", lqr_start=True), seed=7, steps=30)[0]
    assert res["mpc_returns"] == [ret] and res["steps"] == [30]
