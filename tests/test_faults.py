"""Fault injection (gpslab.faults.FaultySimulator): what the sampler, MDGPS and iLQR do when the
simulator returns NaN rows, raises, or blows up at a chosen step."""

from __future__ import annotations

import csv
import warnings

import gymnasium
import numpy as np
import pytest

import gpslab  # noqa: F401
from gpslab.algos import MDGPS
from gpslab.faults import FaultySimulator, InjectedFault
from gpslab.lq import LinearGaussianController
from gpslab.sampling import DIVERGED, SimulationError, sample
from gpslab.simulator import as_simulator

T = 40
CONDS = np.array([[np.pi / 2 - 0.2, 0.0], [np.pi / 2 + 0.2, 0.0]])
SMALL = dict(iterations=3, samples_per_condition=3, policy_iterations=60, hidden=(16,),
             init="modelfree", min_samples_per_cluster=10)
S = SMALL["samples_per_condition"]


def pendulum(**kwargs):
    return as_simulator(gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying",
                                       horizon=T, max_torque=5.0, **kwargs))


def noisy_controller(sim, horizon=T):
    n, m = sim.state_dim, sim.action_dim
    return LinearGaussianController(np.zeros((horizon, m, n)), np.zeros((horizon, m)),
                                    np.zeros((horizon + 1, n)), np.zeros((horizon, m)),
                                    np.broadcast_to(0.5 * np.eye(m), (horizon, m, m)).copy())


# -- the wrapper ------------------------------------------------------------------------------------
def test_wrapper_injects_each_fault_only_where_asked():
    sim = pendulum()
    x = np.array([[0.1, 0.0], [0.5, 0.2], [1.0, -0.3]])
    u = np.zeros((3, 1))
    clean = sim.step_state(x, u)
    nan = FaultySimulator(sim, "nan", at_call=1, rows=[1])
    np.testing.assert_array_equal(nan.step_state(x, u), clean)  # call 0: untouched
    out = nan.step_state(x, u)  # call 1: row 1 NaN
    assert np.isnan(out[1]).all() and np.array_equal(out[[0, 2]], clean[[0, 2]])
    np.testing.assert_array_equal(nan.step_state(x, u), clean)  # calls=1: over
    assert nan.injected == [(1, [1])] and nan.calls == 3
    blow = FaultySimulator(sim, "blowup", at_call=0, calls=None, growth=10.0)
    np.testing.assert_allclose(blow.step_state(x, u), 10.0 * clean)
    np.testing.assert_allclose(blow.step_state(x, u), 100.0 * clean)  # compounding
    with pytest.raises(InjectedFault, match="call 2"):
        r = FaultySimulator(sim, "raise", at_call=2)
        r.step_state(x, u), r.step_state(x, u), r.step_state(x, u)
    kicked = FaultySimulator(sim, "kick", at_call=0, rows=[0], kick=np.array([0.0, 3.0]))
    got = kicked.step_state(x, u)
    np.testing.assert_allclose(got[0], sim.step_state(x[:1] + [0.0, 3.0], u[:1])[0])
    np.testing.assert_array_equal(x[0], [0.1, 0.0])  # the caller's array is not changed
    # rollout goes through step_state, so the fault applies there too (its call 1: state x_2)
    roll = FaultySimulator(sim, "nan", at_call=1, rows=[0]).rollout(x[:2], np.zeros((2, 3, 1)))
    assert np.isnan(roll[0, 2:]).all() and np.isfinite(roll[0, :2]).all()
    assert np.isfinite(roll[1]).all()
    # the compiled path would bypass the fault; everything else is the simulator's
    assert nan.native_step() is None and sim.native_step() is not None
    assert nan.dt == sim.dt and nan.cost is sim.cost


@pytest.mark.parametrize("kwargs, match", [
    (dict(mode="smoke", at_call=0), "mode"), (dict(mode="nan", at_call=-1), "at_call"),
    (dict(mode="nan", at_call=0, calls=0), "calls"), (dict(mode="blowup", at_call=0, growth=1),
                                                      "growth"),
    (dict(mode="kick", at_call=0), "kick"), (dict(mode="kick", at_call=0, kick=[1.0]), "kick")])
def test_wrapper_refuses_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FaultySimulator(pendulum(), **kwargs)


# -- the sampler ------------------------------------------------------------------------------------
def test_a_blown_up_row_is_truncated_and_flagged_the_others_untouched():
    sim = pendulum()
    ctrl = noisy_controller(sim)
    clean = sample(sim, ctrl, CONDS, n_samples=S, noise=True, seed=3, native=False)
    # row 4 = condition 1, sample 1; from call 10 on its next state is multiplied by 1e3,
    # 1e6, 1e9, ...: |x| ~ 1e0-1e1 crosses DIVERGED (1e10) at state x_13 or x_14
    faulty = FaultySimulator(sim, "blowup", at_call=10, rows=[4], calls=None)
    run = sample(faulty, ctrl, CONDS, n_samples=S, noise=True, seed=3)
    assert run.finite.tolist() == [[True] * 3, [True, False, True]]
    at = int(run.diverged_at[1, 1])
    assert 12 < at <= 14 and run.diverged_at[run.finite].tolist() == [-1] * 5
    assert np.all(np.abs(run.x[1, 1, :at]) <= DIVERGED) and np.isnan(run.x[1, 1, at:]).all()
    assert np.isinf(run.cost[1, 1])
    keep = run.finite
    np.testing.assert_array_equal(run.x[keep], clean.x[keep])
    np.testing.assert_array_equal(run.cost[keep], clean.cost[keep])


def test_both_sampling_paths_truncate_a_state_beyond_the_bound_alike():
    """The compiled kernel and the batched path apply the same divergence bound (a pendulum
    without a speed limit, so that a huge speed stays huge)."""
    sim = pendulum(max_speed=1e12)
    ctrl = noisy_controller(sim, horizon=5)
    x0 = np.array([[0.3, 0.0], [0.3, 2.0 * DIVERGED]])  # the second starts beyond the bound
    fast = sample(sim, ctrl, x0, noise=True, seed=1, native=True)
    slow = sample(sim, ctrl, x0, noise=True, seed=1, native=False)
    for run in (fast, slow):
        assert run.finite[:, 0].tolist() == [True, False]
        assert run.diverged_at[:, 0].tolist() == [-1, 1]
    np.testing.assert_allclose(fast.x[0], slow.x[0], atol=1e-12)


def test_a_simulator_that_raises_is_named_with_its_time_step():
    sim = FaultySimulator(pendulum(), "raise", at_call=7)
    with pytest.raises(SimulationError, match="time step 7 of 40.*InjectedFault") as info:
        sample(sim, noisy_controller(sim), CONDS, n_samples=2, noise=True, seed=0)
    assert info.value.time_step == 7 and isinstance(info.value.__cause__, InjectedFault)


# -- MDGPS ------------------------------------------------------------------------------------------
def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_mdgps_leaves_a_diverged_sample_out_and_counts_it(tmp_path):
    """NaN in condition 1's sample 2 at time step 9 of iteration 1: the sample is truncated,
    flagged, left out of that iteration's fits, named in a warning and counted in the log;
    training goes on to the end with finite networks and controllers."""
    row, call = 1 * S + 2, 1 * T + 8  # iteration 1 samples on calls T..2T-1; x_9 is call T+8
    sim = FaultySimulator(pendulum(), "nan", at_call=call, rows=[row])
    model = MDGPS(sim, CONDS, seed=0, verbose=0, log_dir=tmp_path, **SMALL)
    with pytest.warns(RuntimeWarning, match=r"iteration 1: 1 sample\(s\) diverged .*condition 1 "
                                            r"sample 2 \(time step 9\)"):
        model.learn()
    assert sim.injected == [(call, [row])]
    assert [h["dropped_samples"] for h in model.history] == [0, 1, 0]
    assert [float(r["train/dropped_samples"]) for r in _rows(tmp_path / "progress.csv")] == \
        [0, 1, 0]
    assert all(np.isfinite(h["cost_mean"]) and np.all(np.isfinite(h["cost"]))
               for h in model.history)
    for c in model.controllers:
        assert np.all(np.isfinite(c.K)) and np.all(np.isfinite(c.k))
    a, _ = model.predict(model.sim.observation(CONDS))
    assert np.all(np.isfinite(a))
    # every sampled transition is counted, the truncated one up to its NaN included
    assert model.num_timesteps == 3 * 2 * S * T


def test_mdgps_blowup_inside_sampling_is_survived():
    """An integration that grows without bound from time step 20 of iteration 2 in two
    samples (beyond 1e10 a few steps later): both are truncated and the run finishes."""
    sim = FaultySimulator(pendulum(), "blowup", at_call=2 * T + 19, rows=[0, 3], calls=None)
    model = MDGPS(sim, CONDS, seed=0, **SMALL)
    with pytest.warns(RuntimeWarning, match="iteration 2: 2 sample"):
        model.learn()
    assert [h["dropped_samples"] for h in model.history] == [0, 0, 2]
    assert np.isfinite(model.history[-1]["policy_loss"])


def test_mdgps_stops_naming_iteration_condition_and_step_and_keeps_its_checkpoint(tmp_path):
    """Every sample of condition 0 turns NaN at time step 5 of iteration 1: too few are left to
    fit, so the run stops with an error naming iteration 1, condition 0 and time step 5; the
    checkpoint of iteration 0 is intact, and resumed on the healthy simulator the run ends
    exactly as one that never met the fault."""
    ck = tmp_path / "ckpt.safetensors"
    sim = FaultySimulator(pendulum(), "nan", at_call=T + 4, rows=list(range(S)))
    model = MDGPS(sim, CONDS, seed=0, checkpoint=ck, **SMALL)
    with pytest.raises(SimulationError, match=r"iteration 1: fewer than 2 usable samples "
                                              r"\(condition 0: samples \[0, 1, 2\] unusable, "
                                              r"the first diverged at time step 5\)"):
        model.learn()
    assert len(model.history) == 1
    resumed = MDGPS.resume(ck, pendulum())
    assert resumed.iteration_count == 1
    resumed.learn()
    clean = MDGPS(pendulum(), CONDS, seed=0, **SMALL).learn()
    np.testing.assert_allclose([h["cost_mean"] for h in resumed.history],
                               [h["cost_mean"] for h in clean.history], rtol=1e-9)
    obs = clean.sim.observation(CONDS)
    np.testing.assert_allclose(resumed.predict(obs)[0], clean.predict(obs)[0], atol=1e-9)


def test_mdgps_simulator_raising_names_the_iteration_and_step(tmp_path):
    sim = FaultySimulator(pendulum(), "raise", at_call=2 * T + 11)
    model = MDGPS(sim, CONDS, seed=0, checkpoint=tmp_path / "ck.safetensors", **SMALL)
    with pytest.raises(SimulationError, match="iteration 2, sampling conditions 0-1 .*time step "
                                              "11 of 40.*InjectedFault") as info:
        model.learn()
    assert info.value.time_step == 11
    assert MDGPS.resume(tmp_path / "ck.safetensors", pendulum()).iteration_count == 2


@pytest.mark.usefixtures("in_tmp_dir")  # MuJoCo logs the blow-up to ./MUJOCO_LOG.TXT
def test_superball_physics_blowup_inside_sampling_truncates_the_sample():
    """A real MuJoCo failure: a 1e4 m/s kick makes the SUPERball integration unstable (MuJoCo
    resets it, the env's simulator returns the row as NaN). MDGPS truncates that sample,
    flags it, and trains on."""
    from gpslab.envs.superball import SuperballEnv

    env = SuperballEnv(horizon=8, nthread=1)
    x0s = np.stack([env.reset(options={"face": f})[1]["state"] for f in (0, 5)])
    kick = np.zeros(env.state_dim)
    kick[36:72] = 1e4  # every rod's velocity
    # iteration 1 (calls 8-15 after the gait's 8 initial steps), condition 1 sample 0, step 3
    sim = FaultySimulator(as_simulator(env), "kick", at_call=8 + 8 + 2, rows=[3], kick=kick)
    model = MDGPS(sim, x0s, seed=0, iterations=2, samples_per_condition=3, horizon=8,
                  init="baseline", hidden=(8,), policy_iterations=20, min_samples_per_cluster=4,
                  max_samples=2, s_step_targets="residual", on_policy=False)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        model.learn()
    msgs = [str(w.message) for w in seen if issubclass(w.category, RuntimeWarning)]
    assert any("iteration 1: 1 sample(s) diverged" in m and "condition 1 sample 0 (time step 3)"
               in m for m in msgs), msgs
    assert [h["dropped_samples"] for h in model.history] == [0, 1]
    assert np.all(np.isfinite(model.history[-1]["cost"]))
    env.close()


# -- iLQR -------------------------------------------------------------------------------------------
H = 60  # iLQR's horizon here; calls: the initial rollout 0..H-1, then per iteration one batched
# finite-difference call and H line-search calls (the wrapper hides the compiled path)


def ilqr_pendulum():
    return as_simulator(gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only",
                                       horizon=H, max_torque=5.0))


def _per_iteration(k):
    """The first line-search call of iteration k (1-based; the run converges at iteration 3,
    after its finite differences)."""
    return H + (k - 1) * (H + 1) + 1


def test_ilqr_rejects_a_line_search_that_blows_up_and_recovers():
    """Every candidate of iteration 2's line search blows up from its time step 10: the step is
    rejected (lambda raised), the next iterations go on from the last accepted trajectory, and
    the run ends with a finite policy at the cost an unfaulted run reaches."""
    from gpslab.algos import ILQR

    clean = ILQR(ilqr_pendulum(), derivatives="fd", max_iter=60).learn()
    sim = FaultySimulator(ilqr_pendulum(), "blowup", at_call=_per_iteration(2) + 9, calls=H - 9)
    model = ILQR(sim, derivatives="fd", max_iter=60).learn()
    assert sim.injected and sim.injected[0][0] == _per_iteration(2) + 9
    second = model.history[2]
    assert not second["accepted"] and model.history[3]["lambda"] > second["lambda"]
    # every candidate of that line search diverged, and the log counts them
    assert second["diverged_candidates"] == len(model.alphas)
    assert "diverged_candidates" not in model.history[1]
    assert all(np.isfinite(a).all() for a in (model.K, model.k, model.x_bar, model.u_bar))
    np.testing.assert_allclose(model.cost, clean.cost, rtol=1e-3)


def test_ilqr_leaves_out_a_nan_candidate_and_takes_another():
    """NaN in the full step's row (alpha = 1, row 0) of iteration 1: a shorter step is taken."""
    from gpslab.algos import ILQR

    sim = FaultySimulator(ilqr_pendulum(), "nan", at_call=_per_iteration(1) + 5, rows=[0])
    model = ILQR(sim, derivatives="fd", max_iter=5).learn()
    first = model.history[1]
    assert first["accepted"] and first["alpha"] < 1.0 and first["diverged_candidates"] == 1
    assert all(np.isfinite(a).all() for a in (model.K, model.k))


def test_ilqr_simulator_raising_in_the_line_search_names_iteration_start_and_step(tmp_path):
    """The simulator raises at time step 12 of iteration 2's line search: the error names the
    iteration, the start and the time step; the checkpoint of iteration 1 is intact, and
    resumed on the healthy simulator the run ends as one that never met the fault."""
    from gpslab.algos import ILQR

    ck = tmp_path / "ilqr.safetensors"
    sim = FaultySimulator(ilqr_pendulum(), "raise", at_call=_per_iteration(2) + 12)
    model = ILQR(sim, derivatives="fd", max_iter=30, checkpoint=ck)
    with pytest.raises(SimulationError, match=r"iteration 2, line search from x0=\[.*\]: the "
                                              r"simulator raised at time step 12 of 60 "
                                              r"\(InjectedFault") as info:
        model.learn()
    assert info.value.time_step == 12
    resumed = ILQR.resume(ck, ilqr_pendulum())
    assert len(resumed.history) == 2  # iteration 0 (the start) and iteration 1
    resumed.learn()
    clean = ILQR(ilqr_pendulum(), derivatives="fd", max_iter=30).learn()
    np.testing.assert_allclose(resumed.cost, clean.cost, rtol=1e-12)
    np.testing.assert_allclose(resumed.K, clean.K, rtol=1e-9, atol=1e-12)


def test_ilqr_simulator_raising_in_the_derivatives_names_the_iteration():
    from gpslab.algos import ILQR

    # iteration 3's finite differences (the run converges there, before any line search)
    sim = FaultySimulator(ilqr_pendulum(), "raise", at_call=_per_iteration(3) - 1)
    with pytest.raises(SimulationError, match=r"iteration 3, derivatives along the trajectory "
                                              r"from x0=.*InjectedFault") as info:
        ILQR(sim, derivatives="fd", max_iter=30).learn()
    assert info.value.time_step == -1 and isinstance(info.value.__cause__, InjectedFault)
