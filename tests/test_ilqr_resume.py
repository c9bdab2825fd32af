"""iLQR training checkpoints: a run interrupted after any iteration and resumed is the
uninterrupted run exactly (the optimiser is deterministic); tampered and foreign files are
refused naming the problem; a gps-train run killed with SIGKILL twice and resumed twice ends
with the uninterrupted run's policy, summary and progress.csv."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from conftest import edit_header  # tests/ is on sys.path
from killing import (
    assert_same_summary,
    assert_same_tensors,
    checkpoint_results,
    gps_train,
    kill,
    progress_rows,
    start,
    summary,
    wait_for,
)

import gpslab  # noqa: F401
from gpslab.algos import ILQR
from gpslab.serialization import PolicyFileError
from gpslab.trajectory import Trajectory

T = 137
#: tol 0: the run goes on past convergence, where steps are rejected and lambda rises (from
#: iteration 17 on); max_iter stops it first
OPTS = dict(init="zeros", seed=0, tol=0.0, tol_grad=0.0, max_iter=25)


def make_env(**kw):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only", horizon=T,
                          max_torque=5.0, **kw)


def _stop_after(k):
    return lambda locals_, globals_: locals_["iteration"] < k


@pytest.fixture(scope="module")
def full():
    return ILQR(make_env(), **OPTS).learn()


def _assert_same_run(res, ref):
    assert res.n_iter == ref.n_iter and res.stop_reason == ref.stop_reason
    assert res.converged == ref.converged
    assert res.num_timesteps == ref.num_timesteps
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)
    for name in ("K", "k", "x_bar", "u_bar", "x_init", "u_init"):
        np.testing.assert_allclose(getattr(res, name), getattr(ref, name), rtol=1e-9,
                                   atol=1e-12, err_msg=name)
    assert len(res.history) == len(ref.history)
    for key in ("cost", "lambda", "alpha", "accepted", "num_timesteps"):
        np.testing.assert_allclose([float(h[key]) for h in res.history],
                                   [float(h[key]) for h in ref.history], rtol=1e-9, err_msg=key)


def test_the_problem_has_rejected_steps(full):
    # what the resume test below claims to cover: a rejection at 17, after which lambda rose
    acc = [h["accepted"] for h in full.history]
    assert acc[16] and not acc[17] and full.history[18]["lambda"] > full.history[17]["lambda"]
    assert full.stop_reason == "max_iter" and full.n_iter == 25


# 17, 18: right after rejected steps; 25: after the last iteration, before the final gains
@pytest.mark.parametrize("k", [1, 4, 17, 18, 25])
def test_resume_after_iteration_k_equals_the_uninterrupted_run(tmp_path, full, k):
    ck = tmp_path / "ck.safetensors"
    part = ILQR(make_env(), checkpoint=ck, **OPTS).learn(callback=_stop_after(k))
    assert part.n_iter == k and part.stop_reason == "callback"
    res = ILQR.resume(ck, env=make_env())
    assert res.n_iter == k and len(res.history) == k + 1
    res.learn()
    _assert_same_run(res, full)
    # the checkpoint it kept writing is the finished run's: it loads as the final policy
    final = ILQR.load(ck)
    np.testing.assert_allclose(final.K, full.K, rtol=1e-9, atol=1e-12)


def test_second_order_resume_equals_the_uninterrupted_run(tmp_path):
    # DDP with finite differences: the second-order terms of the kept LQ model are saved too
    opts = dict(OPTS, second_order=True, derivatives="fd", native=False, max_iter=20)
    ref = ILQR(make_env(), **opts).learn()
    ck = tmp_path / "ck.safetensors"
    ILQR(make_env(), checkpoint=ck, **opts).learn(callback=_stop_after(17))
    assert ILQR.resume(ck).n_iter == 17  # the saved env is re-made
    _assert_same_run(ILQR.resume(ck, env=make_env()).learn(), ref)


def test_resume_honours_the_interrupted_budget(tmp_path):
    budget = 12_000
    ref = ILQR(make_env(), **OPTS).learn(total_timesteps=budget)
    assert ref.stop_reason == "total_timesteps" and ref.n_iter < 25
    ck = tmp_path / "ck.safetensors"
    ILQR(make_env(), checkpoint=ck, **OPTS).learn(total_timesteps=budget, callback=_stop_after(3))
    _assert_same_run(ILQR.resume(ck, env=make_env()).learn(), ref)
    # the budget-stopped run's checkpoint resumed: the budget is spent, nothing more runs
    _assert_same_run(ILQR.resume(ck, env=make_env()).learn(), ref)


def test_a_finished_runs_checkpoint_resumes_to_nothing_more(tmp_path, full):
    ck = tmp_path / "ck.safetensors"
    ILQR(make_env(), checkpoint=ck, **OPTS).learn()
    res = ILQR.resume(ck, env=make_env())
    n = res.num_timesteps
    res.learn()
    assert res.num_timesteps == n
    _assert_same_run(res, full)


def test_progress_csv_continues_after_resume(tmp_path):
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "run"
    ref = ILQR(make_env(), log_dir=ref_dir, **OPTS).learn()
    ref.logger.close()
    ck = dir_ / "checkpoint.safetensors"
    part = ILQR(make_env(), checkpoint=ck, log_dir=dir_, **OPTS).learn(callback=_stop_after(18))
    part.logger.close()
    assert len(progress_rows(dir_)) == 19  # 18 iterations and the end-of-learn row
    res = ILQR.resume(dir_, env=make_env(), log_dir=dir_).learn()  # the run folder
    res.logger.close()
    rows, want = progress_rows(dir_), progress_rows(ref_dir)
    # one row per iteration, none lost or repeated, then the end-of-learn row
    assert [r["time/iterations"] for r in rows] == [str(i) for i in range(1, 26)] + [""]
    assert [r["train/cost"] for r in rows] == [r["train/cost"] for r in want]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    ck = tmp_path_factory.mktemp("ck") / "ck.safetensors"
    ILQR(make_env(), checkpoint=ck, **OPTS).learn(callback=_stop_after(18))
    return ck


@pytest.mark.parametrize("key,change,message", [
    ("train.lq.fx", {"dtype": "I64"}, r"'train\.lq\.fx' has dtype int64, expected float64"),
    ("train.prev.fresh.K", {"dtype": "I64"}, r"'train\.prev\.fresh\.K' has dtype int64"),
    ("train.k_warm", {"shape": [T]}, r"'train\.k_warm' has shape \(137,\), expected \(137, 1\)"),
    ("train.lq.lxx", {"shape": [T, 4]}, r"'train\.lq\.lxx' has shape \(137, 4\), expected "
                                        r"\(137, 2, 2\)"),
    ("K", {"dtype": "I64"}, r"'K' has dtype int64, expected float64"),
])
def test_edited_checkpoint_headers_are_refused(checkpoint, tmp_path, key, change, message):
    bad = tmp_path / "bad.safetensors"
    edit_header(checkpoint, bad, key, **change)
    with pytest.raises(PolicyFileError, match=message):
        ILQR.resume(bad, env=make_env())


def test_a_policy_file_is_not_a_checkpoint(tmp_path, full):
    path = full.save(tmp_path / "policy")
    with pytest.raises(PolicyFileError, match="policy file without training state"):
        ILQR.resume(path, env=make_env())
    traj = Trajectory(full.x_bar, full.u_bar, 0.01).save(tmp_path / "traj")
    with pytest.raises(PolicyFileError, match="holds a 'Trajectory', not a 'ILQR'"):
        ILQR.resume(traj, env=make_env())


def test_an_unfinished_checkpoint_is_not_a_policy(checkpoint):
    with pytest.raises(PolicyFileError, match=r"unfinished ILQR run \(iteration 18 of at most "
                                              r"25\).*ILQR\.resume"):
        ILQR.load(checkpoint)


# --------------------------------------------------------------------- killed for real ----
#: an iLQR run of ~45 iterations that lasts a few seconds: a 600-step horizon, RK4, DDP on
#: finite differences through the Python step; tol 0 keeps it going until lambda_max
CLI = ["experiment=track_state_final", "algo.horizon=600", "env.kwargs.integrator=rk4",
       "algo.derivatives=fd", "algo.native=false", "algo.second_order=true", "algo.tol=0",
       "algo.tol_grad=0", "verbose=0"]


@pytest.mark.slow
def test_killed_ilqr_run_resumes_to_the_uninterrupted_result(tmp_path):
    ref = tmp_path / "ref"
    res = gps_train(*CLI, f"hydra.run.dir={ref}")
    assert res.returncode == 0, res.stderr[-3000:]
    n_iter = summary(ref)["iterations"]
    assert n_iter > 30

    run = tmp_path / "run"
    ck = run / "checkpoint.safetensors"
    args = [*CLI, f"hydra.run.dir={run}"]
    # killed (SIGKILL: no cleanup runs) mid-run twice, at different iterations, resumed after each
    for i, kill_after in enumerate((3, 20)):
        proc = start(*args)
        wait_for(lambda n=kill_after: (checkpoint_results(ck) or {}).get("training", {})
                 .get("iteration", -1) >= n, proc, poll=0.05)
        kill(proc)
        assert not (run / "summary.json").exists()  # killed before the end
        saved = ILQR.resume(ck)  # the checkpoint is whole after every kill
        assert kill_after <= saved.n_iter < n_iter
        rows = progress_rows(run)  # ... and progress.csv readable, at least to the checkpoint
        assert [r["time/iterations"] for r in rows[:saved.n_iter]] == [
            str(j) for j in range(1, saved.n_iter + 1)]
        args = [f"resume={run}", "verbose=0", f"hydra.run.dir={tmp_path / f'resumed{i}'}"]
    res = gps_train(*args)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming" in res.stderr + res.stdout

    assert_same_summary(summary(run), summary(ref))
    assert_same_tensors(run / "policy.safetensors", ref / "policy.safetensors")
    # one row per iteration, none lost or repeated across the kills, as the uninterrupted run's
    rows, want = progress_rows(run), progress_rows(ref)
    assert [r["time/iterations"] for r in rows] == [str(j) for j in range(1, n_iter + 1)] + [""]
    for key in ("train/cost", "train/lambda", "time/total_timesteps"):
        assert [r[key] for r in rows] == [r[key] for r in want], key
    for name in ("phase.png", "controls.png", "cost.png"):
        assert (run / name).stat().st_size > 5_000, name
    assert ILQR.load(ck).n_iter == n_iter  # finished: the checkpoint is the final policy


#: iLQR from an RRT plan (thesis 3.5.3): ~20 iterations of a 375-step plan (max_iterations
#: bounds the planner; the wall-clock cap only stops it on a loaded machine)
PLANNED = ["experiment=init_planner", "init=rrt", "init.time_budget=600", "output.plots=false",
           "verbose=0"]


@pytest.fixture(scope="module")
def planned_ref(tmp_path_factory):
    ref = tmp_path_factory.mktemp("planned") / "ref"
    res = gps_train(*PLANNED, f"hydra.run.dir={ref}")
    assert res.returncode == 0, res.stderr[-3000:]
    return ref


def _without(s, *keys):
    return {k: v for k, v in s.items() if k not in keys}


@pytest.mark.slow
def test_killed_planner_initialised_run_resumes_from_its_saved_plan(tmp_path, planned_ref):
    run = tmp_path / "run"
    ck = run / "checkpoint.safetensors"
    proc = start(*PLANNED, f"hydra.run.dir={run}")
    wait_for(lambda: (checkpoint_results(ck) or {}).get("training", {}).get("iteration", -1) >= 3,
             proc, poll=0.02)
    kill(proc)
    plan = Trajectory.load(run / "plan.safetensors")  # saved before training
    res = gps_train(f"resume={run}", "verbose=0", f"hydra.run.dir={tmp_path / 'resumed'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "RRT planner" not in res.stderr + res.stdout  # the saved plan, not a new one
    s = summary(run)
    assert s["planning_time_s"] == plan.info["planning_time_s"]
    assert_same_summary(_without(s, "planning_time_s"),
                        _without(summary(planned_ref), "planning_time_s"))
    assert_same_tensors(run / "policy.safetensors", planned_ref / "policy.safetensors")


@pytest.mark.slow
def test_resume_before_the_first_checkpoint_starts_the_run_again(tmp_path, planned_ref):
    import shutil

    # the folder of a run killed before its first checkpoint: only its configuration
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(planned_ref / "run_config.yaml", run)
    res = gps_train(f"resume={run}", "verbose=0", f"hydra.run.dir={tmp_path / 'resumed'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "starting it from the beginning" in res.stderr + res.stdout
    assert (run / "run_config.yaml").read_text() == (planned_ref / "run_config.yaml").read_text()
    assert_same_summary(_without(summary(run), "planning_time_s"),
                        _without(summary(planned_ref), "planning_time_s"))
    assert ILQR.load(run / "checkpoint.safetensors").n_iter == summary(run)["iterations"]
