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
    mpc = MPC(env, window=40, iterations_per_step=2, seed=0)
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
    mpc = MPC(sim, window=30, iterations_per_step=2, terminal="lqr", lqr_start=True)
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
    mpc = MPC(sim, window=20, iterations_per_step=2, terminal="lqr", lqr_start=True)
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
        mpc = MPC(sim, window=30, iterations_per_step=1, first_iterations=3, warm_start=warm)
        returns[warm] = episode(env, mpc, seed=5)[0]
    assert returns[True] > -200 and returns[False] < -500


def test_time_budget_stops_after_the_first_iteration():
    env = track_state_env()
    free = MPC(env, window=40, iterations_per_step=3)
    tight = MPC(env, window=40, iterations_per_step=3, time_budget_ms=1e-6)
    episode(env, free, seed=0, steps=5)
    episode(env, tight, seed=0, steps=5)
    assert free.step_iterations[0] > 1
    assert tight.step_iterations == [1] * 5


def test_same_seed_same_actions():
    env, sim = pendulum_v1()
    runs = [episode(env, MPC(sim, window=20, terminal="lqr", lqr_start=True, seed=0),
                    seed=11, steps=20)[2] for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.slow
def test_inverted_pendulum_v5_holds_upright():
    sim = make_adapter("InvertedPendulum-v5")
    mpc = MPC(sim, window=15, iterations_per_step=1, first_iterations=5)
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
    mpc = MPC(env, window=30, iterations_per_step=1, init="constant", init_value=1.5,
              ilqr={"armijo": 0.0})
    acts = episode(env, mpc, seed=0, steps=10)[2]
    path = mpc.save(tmp_path / "mpc_pendulum")
    penv, psim = pendulum_v1()
    pmpc = MPC(psim, window=20, terminal="lqr", lqr_start=True)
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
    path = MPC(custom, window=10).save(tmp_path / "m")
    with pytest.warns(UserWarning, match="not a gpslab env id"):
        loaded = MPC.load(path)
    with pytest.raises(ValueError, match="env="):
        loaded.predict(np.zeros(3))
    again = MPC.load(path, env=custom)
    assert again.settings == MPC(custom, window=10).settings


def test_a_file_from_before_the_window_had_its_name_loads_its_horizon_as_the_window(tmp_path):
    from gpslab.serialization import load_arrays, save_arrays

    env = track_state_env()
    mpc = MPC(env, window=12, iterations_per_step=1, first_iterations=2)
    path = mpc.save(tmp_path / "new")
    arrays, meta = load_arrays(path, kind="MPC")
    assert (meta["hyperparameters"]["window"], meta["hyperparameters"]["horizon"]) == (12, None)
    # the settings as such a file held them: the window under "horizon", no "window" key
    old = dict(meta["hyperparameters"])
    old["horizon"] = old.pop("window")
    old_path = save_arrays(tmp_path / "old", arrays, kind="MPC",
                           metadata={**meta, "hyperparameters": old})
    loaded = MPC.load(old_path, env=env)
    assert (loaded.window, loaded.horizon) == (12, 240)  # the window kept, the env's episode
    assert loaded.settings == MPC.load(path, env=env).settings
    a = episode(env, loaded, seed=0, steps=3)[2]
    np.testing.assert_array_equal(a, episode(env, MPC.load(path, env=env), seed=0, steps=3)[2])


def test_bad_options_raise_naming_the_option():
    env = track_state_env()
    for kwargs, name in (({"horizon": 0}, "horizon"), ({"window": 0}, "window"),
                         ({"window": 2.5}, "window"), ({"iterations_per_step": 0},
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
        MPC(env, window=10, init=np.zeros((9, 1)))
    with pytest.raises(ValueError, match="goal must have shape"):
        MPC(env, terminal="lqr", goal=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not held"):
        MPC(env, terminal="lqr", goal=[np.pi / 2, 0.0])  # gravity moves it
    # horizon is the episode: one that is not the env's is refused, pointing at the window
    with pytest.raises(ValueError, match=r"horizon is the episode length .*\(240\), got 40; "
                                         r"MPC's planning window is 'window'"):
        MPC(env, horizon=40)
    assert MPC(env, horizon=240).horizon == MPC(env).horizon == 240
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
                    "algo.horizon=100", "algo.window=30", "algo.iterations_per_step=1",
                    f"hydra.run.dir={tmp_path / 'mpc'}")
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((tmp_path / "mpc" / "summary.json").read_text())
    assert (s["horizon"], s["window"]) == (100, 30)  # the episode, and the plan within it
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
    mpc = MPC(env, window=30, iterations_per_step=1)
    ret = episode(env, mpc, seed=0)[0]  # the start is deterministic (start_noise = 0)
    with pytest.warns(UserWarning, match="Monitor"):
        mean, _ = evaluate_policy(mpc, mpc.get_env(), n_eval_episodes=1)
    # DummyVecEnv keeps each step's reward in a float32 buffer
    assert mean == pytest.approx(ret, rel=1e-6)


def test_mpc_plans_on_superball_through_predict_state():
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=5)
    obs, info = env.reset(seed=0)
    mpc = MPC(env, window=2, iterations_per_step=1, first_iterations=1)
    n0 = mpc.num_timesteps
    action, state = mpc.predict_state(info["state"], episode_start=np.array([True]))
    assert env.action_space.contains(action) and state.tolist() == [1]
    # its env-provided Jacobians simulate: they are counted with the rollouts
    assert mpc.num_timesteps - n0 == mpc.step_transitions[0] > 2 * 2
    with pytest.raises(ValueError, match="full_state"):  # its default obs is not the state
        mpc.predict(obs)


def _markdown_rows(text: str, header: str) -> list[dict[str, str]]:
    """The rows of the markdown table printed after the line ``header``, keyed by column."""
    lines = text.split(header, 1)[1].strip().splitlines()
    cols = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(cols, (c.strip() for c in line.strip().strip("|").split("|")))))
    return rows


@pytest.mark.slow
def test_benchmark_and_returns_scripts_run(capsys):
    import time

    from gpslab.scripts import bench_mpc, mpc_returns

    # the benchmark checks adapter and Python step equal on the timed states, then prints
    t0 = time.perf_counter()
    assert bench_mpc.main(["--repeats", "1", "--steps", "3"]) == 0
    wall = time.perf_counter() - t0
    out = capsys.readouterr().out
    per_transition = {r["env"]: r for r in _markdown_rows(out, "Python step:\n")}
    assert set(per_transition) == {"dm_control/pendulum-swingup-v0", "InvertedPendulum-v5",
                                   "Pendulum-v1"}
    for name, row in per_transition.items():
        sim = make_adapter(name)
        assert float(row["set_state + step + get_state"]) > 0
        if row["adapter"] == "MujocoAdapter":
            # one iLQR iteration's finite differences over a 50-step window: 50 * 2 (n + m)
            assert int(row["rows"]) == 50 * 2 * (sim.state_dim + sim.action_dim)
            fd, py = float(row["adapter, FD batch"]), float(row["set_state + step + get_state"])
            assert fd > 0
            # the ratio printed is the two timings printed (up to their rounding)
            assert float(row["ratio (FD batch)"].rstrip("x")) == pytest.approx(py / fd, rel=0.1,
                                                                               abs=0.1)
    planning = _markdown_rows(out, "vs the control period:\n")
    assert [r["env"] for r in planning] == [*mpc_returns.CONFIGS, "gpslab/Pendulum-track-state-v0"]
    spent_s = 0.0
    for row in planning:
        assert int(row["steps"]) == 3  # the steps asked for
        med, mean, first = (float(row[k]) for k in ("median", "mean", "first step"))
        assert 0 < med and 0 < mean and 0 < first
        assert float(row["transitions / step"]) > 0
        spent_s += 3 * mean / 1e3
        name = row["env"]
        dt = (make_adapter(name).dt if name in mpc_returns.CONFIGS
              else gymnasium.make(name).unwrapped.dt)
        assert float(row["control period"]) == pytest.approx(1e3 * dt, abs=0.5)
    assert spent_s < wall  # the planning time it reports is time that passed, in ms

    # the returns script scores what an independent closed loop scores: the same settings, a
    # fresh MPC per start, this file's own episode loop over the env's rewards
    config = dict(window=10, terminal="lqr", lqr_start=True)
    res = mpc_returns.evaluate("Pendulum-v1", [7, 8], max_steps=30, config=config)
    env, sim = pendulum_v1()
    rets = [episode(env, MPC(sim, **config), seed=s, steps=30)[0] for s in (7, 8)]
    assert res["mpc_returns"] == rets and res["steps"] == [30, 30]
    assert res["mpc_median"] == pytest.approx(np.median(rets))
    assert res["mpc_mean"] == pytest.approx(np.mean(rets))
    assert res["mpc_min"] == min(rets)
    assert res["ms_per_step_median"] > 0 and res["control_period_ms"] == pytest.approx(50.0)
    # and its command line prints those returns for its own settings
    assert mpc_returns.main(["--env", "Pendulum-v1", "--seeds", "7"]) == 0
    printed = capsys.readouterr().out
    ret = episode(env, MPC(sim, **mpc_returns.CONFIGS["Pendulum-v1"]), seed=7)[0]
    assert f"MPC returns: {ret:.1f}\n" in printed, printed
