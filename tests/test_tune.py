"""Tuning with Hydra's Optuna sweeper (``+tune=<file>``, configs/tune/): gps-train returns the
summary value ``objective`` names, the sweep runs real trials with the file's search space and
writes the best parameters; a bad objective is refused in one line."""

import subprocess
import sys

import pytest
import yaml


def gps_train(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *args, "verbose=0"],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_optuna_sweep_tunes_sac_on_held_out_episodes(tmp_path):
    res = gps_train("-m", "experiment=pendulum_v1", "algo=sac", "+tune=sac_pendulum_v1",
                    "algo.total_timesteps=120", "algo.learning_starts=40", "algo.net_arch=[8,8]",
                    "returns.episodes=2", "hydra.sweeper.n_trials=3", "hydra.launcher.n_jobs=1",
                    f"hydra.sweep.dir={tmp_path}")
    assert res.returncode == 0, res.stderr[-3000:]
    best = yaml.safe_load((tmp_path / "optimization_results.yaml").read_text())
    assert set(best["best_params"]) == {"algo.learning_rate", "algo.batch_size", "algo.gamma",
                                        "algo.tau", "algo.train_freq"}
    assert 1e-4 <= best["best_params"]["algo.learning_rate"] <= 3e-3
    trials = sorted(p for p in tmp_path.iterdir() if p.is_dir())
    assert len(trials) == 3
    values = []
    for t in trials:
        cfg = yaml.safe_load((t / "run_config.yaml").read_text())
        assert cfg["seed"] == 1000 and cfg["returns"]["seed"] == 31000000  # not the reported
        s = yaml.safe_load((t / "summary.json").read_text())
        values.append(s["held_out_return_mean"])
    assert best["best_value"] == pytest.approx(max(values))  # maximised, the objective's value
    assert len({round(v, 6) for v in values}) > 1  # the trials differ


def test_an_objective_that_is_not_a_summary_number_is_refused(tmp_path):
    res = gps_train("experiment=pendulum_v1", "algo=sac", "objective=no_such_key",
                    "algo.total_timesteps=60", "algo.learning_starts=30", "algo.net_arch=[8,8]",
                    "returns.episodes=1", "output.plots=false", f"hydra.run.dir={tmp_path}")
    assert res.returncode == 2
    assert "objective 'no_such_key' is not a number" in res.stderr
    assert "held_out_return_mean" in res.stderr  # the numbers it could have named
