"""MPC-guided MDGPS: ``init="mpc"`` (initial controllers from closed-loop MPC) and
``teacher="mpc"`` (MPC relabels the network's own states), against LQ theory on a linear
system, with the rollout and planning transitions checked against an independent count of
the simulator's calls."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.linalg
from conftest import count_rows  # tests/ is on sys.path
from linear_system import LinearSim, Quadratic

from gpslab.algos import MDGPS

A = np.array([[1.0, 0.1], [0.0, 1.0]])  # a double integrator at 10 Hz
B = np.array([[0.005], [0.1]])
Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
CONDS = np.array([[1.0, 0.0], [-0.6, 0.4]])
T = 25
#: MPC with the exact cost-to-go at the window's end: on an LQ problem its first-step gain is
#: the infinite-horizon LQR gain (iLQR's regularisation made negligible)
MPC = dict(window=8, terminal="lqr", goal=[0.0, 0.0], first_iterations=3, iterations_per_step=1,
           ilqr={"lambda_init": 1e-9, "lambda_min": 1e-9})


def make_sim():
    return LinearSim(A, B, Quadratic(Q, R, 10.0 * Q))


def lqr_gain():
    """u = K x of the infinite-horizon LQR, by scipy's DARE (iLQR's convention: cost
    0.5 x'Qx + 0.5 u'Ru, so Q and R as they are)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def test_init_mpc_feedback_is_the_lqr_gain():
    model = MDGPS(make_sim(), CONDS, horizon=T, init="mpc", mpc=MPC, seed=0, init_var=0.5)
    K = lqr_gain()
    for c, ctrl in enumerate(model.controllers):
        np.testing.assert_allclose(ctrl.K, np.broadcast_to(K, (T, 1, 2)), rtol=1e-6, atol=1e-8)
        # the reference is the LQR closed loop from the condition, its controls the LQR law
        x = [CONDS[c]]
        for _ in range(T):
            x.append(A @ x[-1] + B @ (K @ x[-1]))
        np.testing.assert_allclose(ctrl.x_ref, np.array(x), atol=1e-7)
        np.testing.assert_allclose(ctrl.u_ref, np.array(x[:-1]) @ K.T, atol=1e-7)
        np.testing.assert_allclose(ctrl.cov, np.broadcast_to(0.5 * np.eye(1), (T, 1, 1)))
        assert model.init_info[c]["mpc_gains"] == "planner"


def test_rollout_and_planning_transitions_match_an_independent_count():
    sim = count_rows(make_sim())
    model = MDGPS(sim, CONDS, horizon=T, init="mpc", mpc=MPC, seed=0, iterations=2,
                  samples_per_condition=3, policy_iterations=20, hidden=(8,),
                  min_samples_per_cluster=5)
    C = len(CONDS)
    assert model.num_timesteps == sim.rows_evaluated  # every row, once
    assert model.rollout_transitions == C * T  # the MPC closed loops: the system's samples
    assert model.planning_transitions == sim.rows_evaluated - C * T > 0
    model.learn()
    assert model.num_timesteps == sim.rows_evaluated
    summary = model.summary()
    assert summary["rollout_transitions"] == C * T + 2 * C * 3 * T
    assert summary["planning_transitions"] + summary["rollout_transitions"] == sim.rows_evaluated
    # both per-step times measured in this run (their ratio is for a benchmark, not a test)
    assert np.isfinite(summary["mpc_ms_per_step"]) and summary["network_ms_per_step"] > 0
    assert [h["rollout_transitions"] for h in model.history] == [C * T + k * C * 3 * T
                                                                 for k in (1, 2)]


def test_a_planner_without_gains_gets_them_fitted_from_its_rollouts():
    """The sampling planner has no gains: with several (noisy) rollouts the feedback is a
    regression of their controls on their states, near the LQR gain on this LQ problem."""
    sim = make_sim()
    mpc = dict(window=8, planner="sampling", terminal="cost", first_iterations=20,
               iterations_per_step=10, sampling={"method": "cem", "samples": 32, "noise": 0.5,
                                                 "knots": 4, "elites": 6})
    sim.action_low, sim.action_high = np.array([-5.0]), np.array([5.0])
    model = MDGPS(sim, CONDS, horizon=T, init="mpc", mpc=mpc, mpc_rollouts=6, seed=0,
                  init_var=0.01, min_samples_per_cluster=5)
    assert {i["mpc_gains"] for i in model.init_info} == {"fitted"}
    K = np.stack([c.K for c in model.controllers])  # (C, T, 1, 2)
    assert np.all(np.isfinite(K)) and np.abs(K).max() > 0.1
    # negative feedback on position and velocity (the LQR gain's signs) over most steps
    assert np.mean(K[..., 0, 0] < 0) > 0.7 and np.mean(K[..., 0, 1] < 0) > 0.7


def test_teacher_mpc_trains_the_network_on_its_own_states():
    sim = count_rows(make_sim())
    model = MDGPS(sim, CONDS, horizon=T, init="mpc", teacher="mpc", mpc=MPC, seed=0,
                  iterations=3, samples_per_condition=2, policy_iterations=600, hidden=(32,),
                  init_var=0.05, batch_size=64, lr=3e-3, weight_decay=0.0)
    model.learn()
    C = len(CONDS)
    assert model._teacher.rows == 3 * C * 2 * T  # every visited state, aggregated
    assert model.num_timesteps == sim.rows_evaluated
    assert model.rollout_transitions == C * T + 3 * C * 2 * T
    # the network follows the LQR law (what this MPC applies) on states of its own region
    rng = np.random.default_rng(7)
    x = rng.uniform([-0.8, -0.3], [0.8, 0.3], size=(50, 2))
    a, _ = model.predict(x)
    u = x @ lqr_gain().T
    assert np.sqrt(np.mean((a - u) ** 2)) < 0.2 * np.sqrt(np.mean(u ** 2))  # untrained: 1.0
    entry = model.history[-1]
    assert entry["teacher_s"] > 0 and entry["kl"] == [] and entry["dynamics_s"] == 0.0


def test_teacher_run_resumes_exactly(tmp_path):
    opts = dict(horizon=T, init="mpc", teacher="mpc", mpc=MPC, seed=3, iterations=2,
                samples_per_condition=2, policy_iterations=50, hidden=(8,))
    whole = MDGPS(make_sim(), CONDS, **opts).learn()
    ckpt = tmp_path / "ckpt.safetensors"
    first = MDGPS(make_sim(), CONDS, checkpoint=ckpt, **opts)
    first.learn(total_timesteps=1)  # stops after one iteration
    resumed = MDGPS.resume(ckpt, env=make_sim())
    assert resumed._teacher.rows == 1 * len(CONDS) * 2 * T
    resumed.learn()
    x = np.array([[0.3, -0.1], [-0.5, 0.2]])
    np.testing.assert_array_equal(resumed.predict(x)[0], whole.predict(x)[0])
    # the counts too: the rebuilt teacher's setup is not counted a second time
    assert (resumed.num_timesteps, resumed.planning_transitions, resumed.rollout_transitions) \
        == (whole.num_timesteps, whole.planning_transitions, whole.rollout_transitions)
    assert [h["planning_transitions"] for h in resumed.history] == \
        [h["planning_transitions"] for h in whole.history]


def test_sampling_planner_teacher_resumes_exactly(tmp_path):
    """The sampling planner draws from its own stream at every step: a checkpoint keeps it."""
    mpc = dict(window=6, planner="sampling", first_iterations=2, iterations_per_step=1,
               sampling={"samples": 8, "knots": 3})
    opts = dict(horizon=12, init="mpc", teacher="mpc", mpc=mpc, seed=5, iterations=2,
                samples_per_condition=1, policy_iterations=20, hidden=(8,))
    whole = MDGPS(make_sim(), CONDS, **opts).learn()
    ckpt = tmp_path / "ckpt.safetensors"
    MDGPS(make_sim(), CONDS, checkpoint=ckpt, **opts).learn(total_timesteps=1)
    resumed = MDGPS.resume(ckpt, env=make_sim()).learn()
    np.testing.assert_array_equal(resumed._teacher.u, whole._teacher.u)  # the same relabels
    assert resumed.num_timesteps == whole.num_timesteps


def test_conditions_as_a_number_need_something_to_reset():
    with pytest.raises(ValueError, match="has no env and no reset"):
        MDGPS(make_sim(), 3, horizon=T, init="modelfree")


@pytest.mark.parametrize("options, message", [
    (dict(mpc={"horizon": 5}), "mpc.horizon is set by MDGPS"),
    (dict(mpc={"windw": 5}), "mpc.windw"),
    (dict(mpc={"planner": "lbfgs"}), "mpc.planner"),
    (dict(teacher="expert"), "teacher"),
    (dict(teacher="mpc", variant="trajopt"), "variant='trajopt'"),
    (dict(init="mpc", mpc_rollouts=0), "mpc_rollouts"),
])
def test_bad_mpc_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        MDGPS(make_sim(), CONDS, horizon=T, **options)


@pytest.mark.slow
def test_thesis_pendulum_with_mpc_init_reaches_the_bar_and_reloads(tmp_path):
    """The thesis pendulum task (experiment=pendulum_mdgps_modelfree) with ``init=mpc`` and no
    task knowledge (``init_value`` unused), small settings (6 iterations of 2 samples), on a
    seed and held-out starts that no result uses: >= 90 % of the held-out starts upright; the
    saved network predicts the same in a fresh process."""
    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                    "experiment=pendulum_mdgps_modelfree", "algo.init=mpc", "algo.iterations=6",
                    "algo.samples_per_condition=2", "seed=5", "evaluation.seed=5151",
                    "evaluation.starts=10", "output.plots=false", "threads=1", "verbose=0",
                    f"hydra.run.dir={run}"],
                   check=True, cwd=tmp_path, env=dict(os.environ, MUJOCO_GL="egl"),
                   capture_output=True, timeout=1200)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["best_held_out_success"] >= 0.9, summary
    assert summary["rollout_transitions"] == 9 * 180 + 6 * 9 * 2 * 180
    assert summary["planning_transitions"] > 10 * summary["rollout_transitions"]
    obs = np.array([[np.cos(a), np.sin(a), v] for a, v in zip(np.linspace(0, 6, 7),
                                                             np.linspace(-2, 2, 7))])
    np.save(tmp_path / "obs.npy", obs)
    here = MDGPS.load(run / "policy.safetensors").predict(obs)[0]
    code = textwrap.dedent(f"""
        import json, numpy as np
        from gpslab.algos import MDGPS
        a, _ = MDGPS.load({str(run / 'policy.safetensors')!r}).predict(
            np.load({str(tmp_path / 'obs.npy')!r}))
        print(json.dumps(a.tolist()))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    np.testing.assert_array_equal(np.array(json.loads(out.stdout.strip().splitlines()[-1]),
                                           dtype=here.dtype), here)


def test_bench_distill_times_network_and_mpc_on_the_same_states(tmp_path):
    """scripts/bench_distill.py on a (tiny, untrained-for-the-bar) Pendulum-v1 network: the
    episode is the network's, the MPC recipe plans from each of its states."""
    from gpslab.adapters import make_adapter
    from gpslab.scripts.bench_distill import bench

    sim = make_adapter("Pendulum-v1")
    model = MDGPS(sim, np.array([[3.0, 0.0]]), horizon=20, init="modelfree", iterations=1,
                  samples_per_condition=2, policy_iterations=5, hidden=(8,), seed=0).learn()
    path = model.save(tmp_path / "policy")
    out = bench(str(path), "pendulum_v1", seed=3, steps=6)
    assert out["steps"] == 6 and out["control_period_ms"] == 50.0
    assert out["mpc_ms_per_step"] > 0 and out["network_ms_per_step"] > 0
    assert np.isfinite(out["network_return"]) and out["network_return"] < 0  # the env's reward
