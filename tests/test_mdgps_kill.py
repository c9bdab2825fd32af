"""A small MDGPS pendulum run through gps-train, killed with SIGKILL at three different moments and
resumed after each, ends with the uninterrupted run's result: summary figures, policy tensors,
the best policy, progress.csv and the learning curve (MDGPS is deterministic given the seed and
the thread count)."""

from __future__ import annotations

import csv
import random
import time

import pytest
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

#: 4 iterations of the model-free pendulum experiment, a smaller S-step and held-out set; one
#: thread (the result depends on the thread count)
CLI = ["experiment=pendulum_mdgps_modelfree", "algo.iterations=4", "algo.policy_iterations=200",
       "evaluation.starts=4", "threads=1", "output.plots=false", "verbose=0"]
ITERATIONS = 4


def _iterations_done(ck):
    return (checkpoint_results(ck) or {}).get("iteration_count", 0)


def _curve(run):
    with (run / "learning_curve.csv").open() as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


@pytest.mark.slow
def test_killed_mdgps_run_resumes_to_the_uninterrupted_result(tmp_path):
    from gpslab.algos import MDGPS

    ref = tmp_path / "ref"
    res = gps_train(*CLI, f"hydra.run.dir={ref}")
    assert res.returncode == 0, res.stderr[-3000:]

    run = tmp_path / "run"
    ck = run / "checkpoint.safetensors"
    # 1: mid-iteration, right after the first iteration's checkpoint appears
    proc = start(*CLI, f"hydra.run.dir={run}")
    wait_for(lambda: _iterations_done(ck) >= 1, proc, poll=0.05)
    kill(proc)
    done = MDGPS.load(ck).iteration_count  # whole after the kill (written atomically)
    assert 1 <= done < ITERATIONS and not (run / "summary.json").exists()
    assert len(progress_rows(run)) >= done
    resume = [f"resume={run}", "verbose=0"]
    rng = random.Random(20261215)
    # 2: resumed, killed at a random moment inside the iteration after the next checkpoint
    proc = start(*resume, f"hydra.run.dir={tmp_path / 'resumed0'}")
    wait_for(lambda: _iterations_done(ck) >= done + 1, proc, poll=0.05)
    time.sleep(rng.uniform(0.0, 0.5))
    kill(proc)
    assert done < MDGPS.load(ck).iteration_count < ITERATIONS
    done = MDGPS.load(ck).iteration_count
    # 3: resumed, killed after a random delay: start-up, an iteration or a checkpoint write
    proc = start(*resume, f"hydra.run.dir={tmp_path / 'resumed1'}")
    time.sleep(rng.uniform(0.5, 2.5))
    assert proc.poll() is None, "the resumed run ended before it could be killed"
    kill(proc)
    assert done <= MDGPS.load(ck).iteration_count < ITERATIONS
    res = gps_train(*resume, f"hydra.run.dir={tmp_path / 'resumed2'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming" in res.stderr + res.stdout

    assert not sorted(run.rglob("*.tmp"))  # temporary files of killed writes were cleared
    assert_same_summary(summary(run), summary(ref))
    assert summary(run)["iterations"] == ITERATIONS
    for name in ("policy.safetensors", "best_policy.safetensors"):
        assert_same_tensors(run / name, ref / name)
    # one progress row per iteration, none lost or repeated, the same figures
    rows, want = progress_rows(run), progress_rows(ref)
    assert [r["time/total_timesteps"] for r in rows] == [r["time/total_timesteps"] for r in want]
    assert len(rows) == ITERATIONS
    for key in ("train/cost", "train/kl", "train/eta"):
        assert [float(r[key]) for r in rows] == pytest.approx([float(r[key]) for r in want],
                                                              rel=1e-9), key
    assert _curve(run) == _curve(ref)
