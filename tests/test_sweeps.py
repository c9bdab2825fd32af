"""Multirun sweeps: threads per job (gpslab.threads) and the launchers that run them
(joblib on this machine's cores, submitit's local executor, a local Ray instance)."""

import csv
import json
import subprocess
import sys
import textwrap

import pytest

from gpslab.threads import ENV_VARS, resolve_threads

JOBLIB = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
RAY = "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"
SUBMITIT_LOCAL = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher"
SUBMITIT_SLURM = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
BASIC = "hydra._internal.core_plugins.basic_launcher.BasicLauncher"


def gps_train(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *args],
                          capture_output=True, text=True, timeout=timeout)


def _cores():
    from joblib import cpu_count

    return cpu_count()


# ---------------------------------------------------------------------------------- the rule


@pytest.mark.parametrize("launcher,cores,expected", [
    ({"_target_": JOBLIB, "n_jobs": -1}, 8, 1),   # joblib's default: one job per core
    ({"_target_": JOBLIB, "n_jobs": 2}, 8, 4),
    ({"_target_": JOBLIB, "n_jobs": 3}, 8, 2),    # floor
    ({"_target_": JOBLIB, "n_jobs": 16}, 8, 1),   # more jobs than cores: still 1
    ({"_target_": JOBLIB, "n_jobs": -2}, 8, 1),   # 7 jobs, as joblib counts -2
    ({"_target_": JOBLIB, "n_jobs": -7}, 8, 4),   # 2 jobs
    ({"_target_": JOBLIB, "n_jobs": 1}, 8, 8),
    ({"_target_": JOBLIB, "n_jobs": None}, 8, 8),  # joblib: None means 1 job
    ({"_target_": RAY, "ray": {"init": {"address": None}, "remote": {}}}, 8, 1),  # Ray's 1 CPU
    ({"_target_": RAY, "ray": {"remote": {"num_cpus": 3}}}, 8, 3),
    ({"_target_": RAY, "ray": {"remote": {"num_cpus": 0.5}}}, 8, 1),
    ({"_target_": RAY, "ray": {"remote": {"num_cpus": 16}}}, 8, 8),  # never above the cores
    ({"_target_": SUBMITIT_LOCAL, "cpus_per_task": None}, 8, 1),
    ({"_target_": SUBMITIT_SLURM, "cpus_per_task": 4}, 8, 4),
    ({"_target_": BASIC}, 8, None),               # one job at a time: library defaults
    ({"_target_": "somebody.else.ParallelLauncher"}, 8, 1),
])
def test_automatic_threads_follow_the_launchers_share_of_the_cores(launcher, cores, expected):
    assert resolve_threads(None, multirun=True, launcher=launcher, cores=cores) == expected


def test_single_run_keeps_defaults_and_an_integer_forces_the_count():
    assert resolve_threads(None, multirun=False, cores=8) is None
    assert resolve_threads(3, multirun=False, cores=8) == 3
    # forced beats the launcher's share, in both directions
    assert resolve_threads(5, multirun=True, launcher={"_target_": JOBLIB, "n_jobs": -1},
                           cores=8) == 5
    assert resolve_threads(1, multirun=True, launcher={"_target_": BASIC}, cores=8) == 1


@pytest.mark.parametrize("value", [0, -2, True, 1.5, "two", [1]])
def test_bad_threads_value_is_refused_naming_the_key(value):
    with pytest.raises(ValueError, match=r"^threads must be null \(automatic\) or an integer >= 1"):
        resolve_threads(value, multirun=False, cores=8)


# ------------------------------------------------------------------------ applied in a process

_APPLY = textwrap.dedent("""
    import json, os, sys
    torch_first = sys.argv[1] == "torch-first"
    import numpy, scipy.linalg  # BLAS pools loaded before the limit
    if torch_first:
        import torch
    from gpslab.threads import ENV_VARS, apply_thread_limits
    n = apply_thread_limits({"threads": int(sys.argv[2])})
    import torch  # after the limit, when not before: reads OMP_NUM_THREADS as it loads
    import sklearn.mixture  # scikit-learn's OpenMP runtime, loaded after the limit
    from threadpoolctl import threadpool_info
    print(json.dumps({"applied": n, "torch": torch.get_num_threads(),
                      "pools": [[p["internal_api"], p["num_threads"]] for p in threadpool_info()],
                      "env": {v: os.environ.get(v) for v in ENV_VARS}}))
""")


@pytest.mark.parametrize("order", ["torch-first", "torch-after"])
def test_apply_limits_torch_blas_and_openmp_in_a_fresh_process(order):
    """In a fresh process (the test's own keeps its pools): with the library defaults the
    pools run one thread per core (2 here), after ``threads=1`` every one runs 1."""
    res = subprocess.run([sys.executable, "-c", _APPLY, order, "1"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["applied"] == 1 and out["torch"] == 1
    apis = {api for api, _ in out["pools"]}
    assert "openblas" in apis or "mkl" in apis, out["pools"]   # numpy/scipy's BLAS was found
    assert "openmp" in apis, out["pools"]                      # torch's / scikit-learn's OpenMP
    assert all(n == 1 for _, n in out["pools"]), out["pools"]
    assert out["env"] == {v: "1" for v in ENV_VARS}


def test_library_defaults_use_more_than_one_thread_here():
    """The check above could fail: without a limit this machine's pools use every core."""
    if _cores() < 2:
        pytest.skip("one core: every default is already 1 thread")
    probe = ("import torch, numpy; from threadpoolctl import threadpool_info; "
             "print(torch.get_num_threads(), max(p['num_threads'] for p in threadpool_info()))")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ENV_VARS}
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    assert all(int(n) > 1 for n in res.stdout.split())


@pytest.mark.parametrize("value", ["0", "two", "true"])
def test_gps_train_refuses_a_bad_threads_value_in_one_line(tmp_path, value):
    run_dir = tmp_path / "run"
    res = gps_train(f"hydra.run.dir={run_dir}", f"threads={value}")
    assert res.returncode == 2
    errors = [line for line in res.stderr.splitlines() if "config error" in line]
    assert len(errors) == 1 and "threads" in errors[0], res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    assert not (run_dir / "summary.json").exists()


# ---------------------------------------------------------------------------------- sweeps


def _sweep(sweep, *overrides, horizons="78,137"):
    """A 2-job sweep of experiment 2 (iLQR swing-up, N = 78 and 137 by default); return the
    rows of its summary.csv."""
    res = gps_train("-m", "experiment=track_state_final", f"algo.horizon={horizons}",
                    f"hydra.sweep.dir={sweep}", "verbose=0", "output.plots=false", *overrides)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = list(csv.DictReader((sweep / "summary.csv").open()))
    assert len(rows) == 2, rows
    return rows


@pytest.mark.slow
def test_joblib_sweep_jobs_run_with_their_thread_count(tmp_path):
    """Two joblib jobs on two workers: ``threads=null`` gives cores // 2 (what joblib's loky
    backend also gives its workers), ``threads=2`` forces 2 against loky's default."""
    sweep = tmp_path / "sweep"
    rows = _sweep(sweep, "threads=null,2", "hydra.launcher.n_jobs=2", horizons="78")
    recorded = {}
    for r in rows:  # which job had which value: its own overrides file
        forced = "threads=2" in (sweep / r["job"] / ".hydra" / "overrides.yaml").read_text()
        recorded[forced] = json.loads((sweep / r["job"] / "summary.json").read_text())["threads"]
        assert int(r["threads"]) == recorded[forced]
    assert recorded == {False: max(1, _cores() // 2), True: 2}


@pytest.mark.slow
def test_submitit_local_jobs_get_one_thread_each(tmp_path):
    """submitit's local executor starts every job at once with no limit of its own: without
    gps-train's rule each would run one thread per core."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    rows = _sweep(tmp_path / "sweep", "hydra/launcher=submitit_local",
                  "hydra.launcher.timeout_min=5")
    assert [int(r["threads"]) for r in rows] == [1, 1]


@pytest.mark.slow
def test_sweep_through_ray_launcher(tmp_path):
    """The Ray path (extra ``[ray]``): the same 2-job sweep on a local Ray instance of 2 CPUs
    that the launcher starts and stops (``address=local``: never a cluster already running
    here); both rows in summary.csv, both policies saved."""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    pytest.importorskip("ray")
    sweep = tmp_path / "sweep"
    rows = _sweep(sweep, "hydra/launcher=ray", "hydra.launcher.ray.init.address=local",
                  "+hydra.launcher.ray.init.num_cpus=2",
                  "+hydra.launcher.ray.init.include_dashboard=false")
    assert sorted(int(r["horizon"]) for r in rows) == [78, 137]
    by_h = {int(r["horizon"]): r for r in rows}
    assert float(by_h[137]["final_angle_error"]) < 0.05
    for r in rows:
        assert (sweep / r["job"] / "policy.safetensors").stat().st_size > 0
        assert int(r["threads"]) == 1  # each Ray task asks for 1 CPU by default
