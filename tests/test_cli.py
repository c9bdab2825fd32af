"""gps-train end to end: default experiment, outputs, config validation, multirun sweep."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
EXPERIMENTS = sorted(p.stem for p in (CONFIGS / "experiment").glob("*.yaml"))


def gps_train(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes(experiment):
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}"])
    # every experiment's nodes build what gps-train builds from them (a wrong key or value in a
    # YAML file fails here, before anyone runs it)
    from omegaconf import OmegaConf

    from gpslab.algos.config import algo_settings, make_env
    from gpslab.algos.registry import get_algorithm

    settings = algo_settings(cfg, get_algorithm(cfg.algo.name))
    env = make_env(cfg)
    # the episode follows the horizon (an env gpslab did not write: its own TimeLimit); MPC
    # without one runs the env's episode
    episode = getattr(env.unwrapped, "horizon", env.spec.max_episode_steps)
    # without one runs the env's episode; MDGPS samples a part of an episode it does not
    # own (an env made from config: its network then scores whole episodes)
    assert settings.horizon == episode or (cfg.algo.name == "mpc" and settings.horizon is None) \
        or ("kind" in cfg.env and cfg.algo.name == "mdgps"
            and (episode is None or settings.horizon < episode))
    init = OmegaConf.to_container(cfg.init, resolve=True)
    if init["kind"] in ("rrt", "sst"):
        from gpslab.algos.planners.settings import make_settings

        make_settings(init.pop("kind"), init)
    else:
        assert init["kind"] in ("zeros", "constant")


def test_an_int_of_conditions_draws_the_envs_own_resets():
    """``conditions: 8`` (an env gpslab did not write): the states of resets with seeds seed,
    seed + 1, ..., read through the env's planning simulator."""
    from gpslab.algos.config import build_conditions, make_env
    from gpslab.simulator import as_simulator

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=["experiment=cartpole_mdgps", "seed=40"])
    env = make_env(cfg)
    x0s = build_conditions(cfg, env)
    assert x0s.shape == (8, 4)
    for c in (0, 7):
        env.reset(seed=40 + c)
        np.testing.assert_array_equal(x0s[c], as_simulator(env).get_state())
    assert len({tuple(x) for x in x0s}) == 8  # eight different starts
    cfg.conditions = 0
    with pytest.raises(ValueError, match="conditions must be >= 1"):
        build_conditions(cfg, env)


def test_default_run_writes_outputs_and_reaches_upright(tmp_path):
    run_dir = tmp_path / "run"
    res = gps_train(f"hydra.run.dir={run_dir}", "verbose=0")
    assert res.returncode == 0, res.stderr[-3000:]
    for name in ("policy.safetensors", "summary.json", "progress.csv", "phase.png",
                 "controls.png", "cost.png"):
        assert (run_dir / name).stat().st_size > 0, name
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["experiment"] == "track_state_final" and s["horizon"] == 137
    assert s["final_cost"] < s["initial_cost"]
    assert s["final_angle_error"] < 0.05 and s["final_velocity_error"] < 0.1
    # the saved policy reproduces the closed-loop rollout in this (fresh) process
    import gymnasium

    from gpslab.algos import ILQR

    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only", horizon=137,
                         max_torque=5.0)
    model = ILQR.load(run_dir / "policy.safetensors")
    obs, _ = env.reset(seed=0)
    state, ret = None, 0.0
    for _ in range(137):
        action, state = model.predict(obs, state=state)
        assert np.all(np.abs(action) <= 5.0)
        obs, r, _, trunc, _ = env.step(action)
        ret += r
    assert trunc and -ret == pytest.approx(s["closed_loop_cost"], rel=1e-6)


@pytest.mark.parametrize("override,needle", [
    ("algo.bogus=1", "bogus"),
    ("algo.max_iter=0", "max_iter"),
    ("env.kwargs.dt=-0.01", "dt"),
    ("init.kind=magic", "init.kind"),
    ("algo.name=nope", "algo.name"),
    ("algo.control_limits=soft", "control_limits"),
    ("init=rrt algo.lambda_factor=0.5", "lambda_factor"),
])
def test_bad_config_fails_before_any_work(tmp_path, override, needle):
    run_dir = tmp_path / "run"
    res = gps_train(f"hydra.run.dir={run_dir}", *override.split())
    assert res.returncode != 0
    out = res.stderr + res.stdout
    assert needle in out
    assert "planner:" not in out  # failed before planning (the planner logs when it ran)
    assert not (run_dir / "policy.safetensors").exists()


def _sweep_78_137(sweep, *overrides):
    """Run the N = 78, 137 sweep of experiment 2; return the rows of its summary.csv."""
    res = gps_train("-m", "experiment=track_state_final", "algo.horizon=78,137",
                    f"hydra.sweep.dir={sweep}", "verbose=0", "output.plots=false", *overrides)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = list(csv.DictReader((sweep / "summary.csv").open()))
    assert sorted(int(r["horizon"]) for r in rows) == [78, 137]
    return rows


@pytest.mark.slow
def test_horizon_sweep_runs_in_parallel_and_writes_summary(tmp_path):
    rows = _sweep_78_137(tmp_path / "sweep", "hydra.launcher.n_jobs=2")
    by_h = {int(r["horizon"]): r for r in rows}
    assert float(by_h[137]["final_angle_error"]) < 0.05
    assert all(float(r["final_cost"]) <= float(r["initial_cost"]) for r in rows)


@pytest.mark.slow
def test_sweep_through_submitit_launcher(tmp_path):
    """The cluster path: the same sweep through Hydra's submitit launcher (local executor, the
    engine behind ``hydra/launcher=submitit_slurm``). Each job ran its own swept horizon and
    found what a direct run of its config finds; summary.csv holds each job's own results."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    import yaml

    sweep = tmp_path / "sweep"
    rows = _sweep_78_137(sweep, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5")
    assert sorted(r["job"] for r in rows) == ["0", "1"]  # one row per job, no more
    for row in rows:
        job = sweep / row["job"]
        s = json.loads((job / "summary.json").read_text())
        overrides = yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text())
        assert f"algo.horizon={s['horizon']}" in overrides  # the job ran the value it was given
        assert s["algo"] == "ilqr" and s["experiment"] == "track_state_final"
        # the row is the job's summary (CSV keeps floats exactly: repr round-trips)
        assert int(row["horizon"]) == s["horizon"] and int(row["iterations"]) == s["iterations"]
        for key in ("final_cost", "initial_cost", "final_angle_error", "closed_loop_cost"):
            assert float(row[key]) == s[key], key
        assert s["final_cost"] < s["initial_cost"]
        # a direct run of the job's config (its overrides, its thread count) finds the same
        direct = tmp_path / f"direct{row['job']}"
        res = gps_train(*overrides, f"threads={s['threads']}", f"hydra.run.dir={direct}")
        assert res.returncode == 0, res.stderr[-3000:]
        d = json.loads((direct / "summary.json").read_text())
        for key in ("horizon", "final_cost", "initial_cost", "iterations", "env_steps",
                    "closed_loop_cost", "final_state_error"):
            assert d[key] == s[key], (key, d[key], s[key])
    assert sorted(int(r["horizon"]) for r in rows) == [78, 137]


def test_checkout_check_lists_what_a_run_leaves_and_not_caches(tmp_path):
    """The session-end check of tests/conftest.py: new run folders, figures and logs in a git
    checkout are listed (inside ignored folders too), tool caches and new sources are not."""
    from conftest import stray_paths  # tests/ is on sys.path

    assert stray_paths(tmp_path) is None  # not a git checkout: no check
    subprocess.run(["git", "-C", str(tmp_path), "init", "-q"], check=True)
    (tmp_path / ".gitignore").write_text("outputs/\n__pycache__/\n*.png\nMUJOCO_LOG.TXT\n")
    (tmp_path / "outputs" / "old").mkdir(parents=True)
    (tmp_path / "outputs" / "old" / "summary.json").write_text("{}")
    before = stray_paths(tmp_path)
    assert "outputs/old/summary.json" in before
    run = "outputs/track_state_final/2026-01-01_00-00-00"
    (tmp_path / run / ".hydra").mkdir(parents=True)
    (tmp_path / run / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "phase.png").write_bytes(b"png")
    (tmp_path / "MUJOCO_LOG.TXT").write_text("warning")
    (tmp_path / "policy.safetensors").write_bytes(b"")  # not ignored: untracked
    (tmp_path / "pkg" / "__pycache__").mkdir(parents=True)
    (tmp_path / "pkg" / "__pycache__" / "m.cpython-311.pyc").write_bytes(b"")
    (tmp_path / "pkg" / "new_module.py").write_text("")  # a source being written, not output
    assert stray_paths(tmp_path) - before == {
        "outputs/track_state_final/", f"{run}/", f"{run}/.hydra/", f"{run}/.hydra/config.yaml",
        "docs/phase.png", "MUJOCO_LOG.TXT", "policy.safetensors"}


@pytest.mark.slow
def test_figures_script_writes_figures_and_table(tmp_path):
    from gpslab.scripts.figures import main

    out = tmp_path / "figures"
    assert main(["--only", "track_state_final", "--out", str(out)]) == 0
    assert (out / "track_state_final_phase.png").stat().st_size > 5000
    table = (tmp_path / "results.md").read_text()
    assert "`gps-train experiment=track_state_final`" in table and "| 137 |" in table
