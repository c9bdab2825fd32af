"""SUPERball learning maps (observation of states, canonical state, the gait on states) and
MDGPS on SUPERball through gps-train: a reduced experiment end to end, resume, mode=eval."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import gpslab.policies
from gpslab.envs.superball import ScriptedGait, SuperballEnv
from gpslab.reports.rolling import count_flops
from gpslab.sampling import sample


@pytest.fixture(scope="module")
def env():
    e = SuperballEnv(horizon=1000)
    yield e
    e.close()


@pytest.mark.parametrize("obs", ["state", "sensors", "full_state"])
def test_observation_of_states_is_what_step_returns(obs):
    e = SuperballEnv(obs=obs, horizon=100)
    o, info = e.reset(options={"face": 1})
    rng = np.random.default_rng(0)
    states, seen = [info["state"]], [o]
    for _ in range(25):  # random bang-bang actions: flops, contacts, fast motors
        o, _, _, _, info = e.step(rng.choice([-1.0, 1.0], size=e.action_dim).astype(np.float32))
        states.append(info["state"])
        seen.append(o)
    got = e.observation(np.array(states))
    np.testing.assert_allclose(got, np.array(seen), atol=1e-9)
    np.testing.assert_allclose(e.observation(states[3]), seen[3], atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        e.observation(np.zeros(5))


def test_canonical_state_is_a_symmetry(env):
    _, info = env.reset(options={"face": 2})
    x = info["state"].copy()
    moved = x.copy()
    pos = moved[:36].reshape(6, 6)
    pos[:, :2] += np.array([3.0, -1.5])
    c = env.canonical_state(moved)
    np.testing.assert_allclose(c[:36].reshape(6, 6)[:, :2].mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(env.canonical_state(x)[36:], x[36:])  # velocities, motors kept
    u = np.tile(env.nominal_rest, (2, 1))
    u[:, 3] = 0.7
    nxt = env.step_state(np.stack([x, moved]), u)
    # the physics does not see the translation: the same motion, shifted
    np.testing.assert_allclose(env.canonical_state(nxt[0]), env.canonical_state(nxt[1]),
                               atol=1e-6)
    np.testing.assert_allclose(env.observation(nxt[0]), env.observation(nxt[1]), atol=1e-6)


def test_baseline_policy_on_states_is_the_scripted_gait(env):
    """The gait as a batched function of states rolls exactly as the env-driven gait."""
    faces = [int(f) for f in env.belt_faces[:2]]
    x0s = np.stack([env.reset(options={"face": f})[1]["state"] for f in faces])
    run = sample(env, env.baseline_policy(), x0s, n_samples=1, horizon=60, cost=False)
    gait = ScriptedGait(env)
    for c, f in enumerate(faces):
        obs, info = env.reset(options={"face": f})
        state, tris = None, [info["ground_triangle"]]
        for t in range(60):
            a, state = gait.predict(obs, state)
            np.testing.assert_allclose(env.action_to_control(a), run.u[c, 0, t], atol=1e-6)
            obs, _, _, _, info = env.step(a)
            tris.append(info["ground_triangle"])
        np.testing.assert_array_equal(env.ground_triangles(run.x[c, 0]), tris)
        assert count_flops(tris) >= 2  # it rolls: 6 s of gait, about 2.9 flops


def test_count_flops():
    assert count_flops([2, 2, 9, 9, 6, 6, 12, 7]) == 2
    assert count_flops([3, 3, 3]) == 0
    assert count_flops([10, 2, 11, 2]) == 0  # rocked back onto the same face


CLI_SMALL = ["experiment=superball", "algo.iterations=2", "algo.samples_per_condition=2",
             "algo.horizon=12", "conditions.resets=[{face:0},{face:5}]", "algo.hidden=[16]",
             "algo.policy_iterations=40", "algo.min_samples_per_cluster=8", "algo.max_samples=2",
             "rolling.seconds=3", "rolling.noisy_resets=1", "rolling.curve_seconds=2",
             "rolling.video_seconds=1", "progress_bar=false", "verbose=0", "env.kwargs.nthread=1"]


def _gps_train(*args, cwd, check=True):
    env = dict(os.environ, MUJOCO_GL="egl")
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *args], cwd=cwd,
                          env=env, capture_output=True, text=True, check=check, timeout=900)


@pytest.mark.slow
def test_superball_experiment_killed_then_resumed_end_to_end(tmp_path):
    """A reduced superball run is killed (SIGKILL) after its first checkpoint, resumed with
    ``resume=<run dir>``, and finishes with every output; its saved policy drives the robot
    alone in a fresh process."""
    import signal
    import time

    run_dir = tmp_path / "run"
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.Popen([sys.executable, "-m", "gpslab.scripts.train", *CLI_SMALL,
                             "algo.iterations=3", f"hydra.run.dir={run_dir}"], cwd=tmp_path,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = run_dir / "checkpoint.safetensors"
    deadline = time.monotonic() + 600
    while not ck.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ck.exists() and not (run_dir / "summary.json").exists()
    res = _gps_train(f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'resumed'}",
                     cwd=tmp_path)
    assert "resuming" in res.stderr + res.stdout
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["best_iteration"] in (0, 1, 2) and "best_belt_speed_min" in summary
    for name in ("policy.safetensors", "best_policy.safetensors", "superball.xml",
                 "learning_curve.png",
                 "learning_curve.csv", "rolling.csv", "superball_offline.mp4", "progress.csv"):
        assert (run_dir / name).is_file(), name
    assert summary["iterations"] == 3
    # 2 given + 2 continuing conditions x 2 samples x 12 steps x 3 iterations, plus the gait's
    # rollouts that initialise the 4 conditions: nothing counted twice across the kill
    assert summary["env_steps"] == 3 * 4 * 2 * 12 + 4 * 12
    for key in ("belt_speed_min", "belt_flops_min", "passive_speed_mean", "noisy_speed_mean",
                "gait_belt_speed_mean", "speed_face0", "speed_face5"):
        assert key in summary
    rows = list(csv.DictReader((run_dir / "progress.csv").open()))
    assert len(rows) == 3
    # the learning curve is whole across the kill: one row per iteration, transitions growing
    curve = list(csv.DictReader((run_dir / "learning_curve.csv").open()))
    assert [int(r["iteration"]) for r in curve] == [0, 1, 2]
    assert [int(r["transitions"]) for r in curve] == [4 * 12 + 4 * 2 * 12 * (i + 1)
                                                      for i in range(3)]
    rolled = list(csv.DictReader((run_dir / "rolling.csv").open()))
    assert {r["policy"] for r in rolled} == {"network", "best", "gait"}
    assert {r["start"] for r in rolled} == {"belt", "passive", "noisy"}
    code = textwrap.dedent(f"""
        import numpy as np, gymnasium, gpslab
        from gpslab.algos import MDGPS
        model = MDGPS.load({str(run_dir / 'policy.safetensors')!r})
        env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=20)
        obs, _ = env.reset(options={{"face": 2}})
        for _ in range(20):
            a, _ = model.predict(obs)
            obs, r, term, trunc, info = env.step(a)
        assert a.shape == (12,) and np.all(np.abs(a) <= 1)
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300)
    assert out.stdout.strip() == "ok"


def test_resume_of_a_foreign_folder_is_a_config_error(tmp_path):
    res = _gps_train(f"resume={tmp_path}", "experiment=superball", cwd=tmp_path, check=False)
    assert res.returncode == 2
    assert "resume=" in res.stderr and "run_config.yaml" in res.stderr


def test_bad_reset_condition_is_named(tmp_path):
    res = _gps_train("experiment=superball", "conditions.resets=[{face:9}]",
                     f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path, check=False)
    assert res.returncode == 2
    assert "conditions.resets[0]" in res.stderr and "face" in res.stderr


SWEEP_SMALL = [a for a in CLI_SMALL if not a.startswith(("algo.iterations", "algo.horizon",
                                                          "rolling."))] + [
    "algo.iterations=1", "rolling.seconds=2", "rolling.noisy_resets=0", "rolling.curve_seconds=0",
    "rolling.video_seconds=0", "rolling.baseline=false", "algo.horizon=8,12"]


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["joblib", "submitit_local", "ray"])
def test_horizon_sweep_writes_one_summary(tmp_path, launcher):
    """``gps-train -m experiment=superball algo.horizon=...`` through the local launcher and
    the cluster engines (Slurm's submitit in its local executor, a local Ray instance): one
    summary row per job with the speed per face, the transitions and the wall time; each job
    ran with 1 thread (2 jobs on 2 cores)."""
    if launcher == "submitit_local":
        pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
        extra = ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"]
    elif launcher == "ray":  # a local Ray instance of 2 CPUs, started by the launcher
        pytest.importorskip("hydra_plugins.hydra_ray_launcher")
        extra = ["hydra/launcher=ray", "hydra.launcher.ray.init.address=local",
                 "+hydra.launcher.ray.init.num_cpus=2",
                 "+hydra.launcher.ray.init.include_dashboard=false"]
    else:
        extra = ["hydra.launcher.n_jobs=2"]
    sweep = tmp_path / "sweep"
    _gps_train("-m", *SWEEP_SMALL, f"hydra.sweep.dir={sweep}", *extra, cwd=tmp_path)
    rows = list(csv.DictReader((sweep / "summary.csv").open()))
    assert sorted(int(r["horizon"]) for r in rows) == [8, 12]
    for r in rows:
        h = int(r["horizon"])
        # 2 given + 2 continuing conditions x 2 samples x h steps, plus the gait initialisation
        assert int(r["env_steps"]) == 4 * 2 * h + 4 * h
        assert int(r["threads"]) == 1
        # the two training faces and the two passive faces; the gait is off in this sweep
        assert all(r[f"speed_face{face}"] != "" for face in (0, 5, 3, 4)) and r["wall_time_s"]
        assert (sweep / r["job"] / "policy.safetensors").is_file()


def test_rolling_evaluation_of_the_gait_rolls():
    """The evaluation drives each policy on the env it steps: the scripted gait (which reads
    the env's state) rolls from every belt face and not from the passive ones."""
    import gymnasium

    import gpslab  # noqa: F401
    from gpslab.reports.rolling import RollingEvaluation, rolling_evaluation, summarize

    def make_env(**kw):
        return gymnasium.make("gpslab/SUPERball-MJCF-v0", **{"horizon": 50, **kw})

    ev = RollingEvaluation(seconds=8.0, noisy_resets=1)
    rows = rolling_evaluation(make_env, ScriptedGait, ev)
    s = summarize(rows)
    assert s["belt_flops_min"] >= 2 and s["belt_speed_min"] > 0.15
    assert s["passive_flops_min"] == 0 and abs(s["passive_speed_mean"]) < 0.02
    assert len(rows) == 6 + 2 + 1


SHIPPED = gpslab.policies.path("superball_mdgps")  # package data: a wheel install holds it too


def test_shipped_policy_rolls_faster_than_the_gait():
    """The policy in the repository (README's figures come from it) drives the robot alone, in
    a fresh env without its training env, and rolls faster than the scripted gait, side by
    side from the same belt faces for 15 s."""
    import gymnasium

    import gpslab  # noqa: F401
    from gpslab.algos import MDGPS
    from gpslab.reports.rolling import roll

    model = MDGPS.load(SHIPPED)
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=200)
    for face in (1, 6):
        net = roll(env, model, seconds=15.0, options={"face": face})
        gait = roll(env, ScriptedGait(env), seconds=15.0, options={"face": face})
        assert net["stable"] and net["flops"] >= 5
        assert net["speed"] > gait["speed"] > 0.2, (face, net, gait)


def test_state_observation_is_the_same_for_every_heading():
    """``obs="state"`` is in the heading frame: the resting poses and every step after them
    look the same along any heading, so the shipped policy (trained along +x) rolls along
    another heading as it does along +x."""
    import gymnasium

    import gpslab  # noqa: F401
    from gpslab.algos import MDGPS
    from gpslab.reports.rolling import roll

    e0 = SuperballEnv(horizon=20)
    e1 = SuperballEnv(horizon=20, heading=2.2)
    o0, _ = e0.reset(options={"face": 6})
    o1, _ = e1.reset(options={"face": 6})
    np.testing.assert_allclose(o1, o0, atol=1e-6)
    model = MDGPS.load(SHIPPED)
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=200, heading=-0.9)
    net = roll(env, model, seconds=15.0, options={"face": 6})
    assert net["flops"] >= 5 and net["speed"] > 0.3 and net["lateral"] < 2.0, net
