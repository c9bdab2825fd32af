"""MDGPS end to end on the pendulum: the SB3 contract (learn / predict / save / load,
evaluate_policy, callbacks), honest transition counts, checkpoints, and files that are refused."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import gymnasium
import numpy as np
import pytest
from conftest import count_rows  # tests/ is on sys.path

import gpslab  # noqa: F401
from gpslab.algos import MDGPS
from gpslab.serialization import PolicyFileError

T = 60


def make_env(horizon: int = T):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying", horizon=horizon,
                          max_torque=5.0)


CONDS = np.array([[np.pi / 2 - 0.2, 0.0], [np.pi / 2 + 0.2, 0.0]])
SMALL = dict(iterations=2, samples_per_condition=3, policy_iterations=100, hidden=(16,),
             init="modelfree", min_samples_per_cluster=10)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small run; ``runs`` holds the Samples each iteration drew (the sampler watched)."""
    from gpslab.algos.mdgps import algorithm

    env = make_env()
    seen = count_rows(env.unwrapped)
    ckpt = tmp_path_factory.mktemp("mdgps") / "ckpt.safetensors"
    runs, sample = [], algorithm.sample

    def watched(*args, **kwargs):
        runs.append(sample(*args, **kwargs))
        return runs[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(algorithm, "sample", watched)
        model = MDGPS(env, CONDS, seed=0, checkpoint=ckpt, **SMALL).learn()
    return env, model, seen, ckpt, runs


def test_history_records_sampled_costs_kl_within_the_step_duals_and_time_split(trained):
    """Each log entry's figures are what the iteration did: the costs of the trajectories it
    sampled (recomputed from their states and controls), a C-step KL within its bound
    kl_step * step_mult (10 % tolerance), positive duals, the transitions it sampled, and a
    time split that adds up to iteration_s and fits in the wall time between entries."""
    env, model, _, _, runs = trained
    s, cost = model.settings, env.unwrapped.cost
    C, S = CONDS.shape[0], s.samples_per_condition
    assert len(model.history) == len(runs) == 2
    prev_wall, prev_steps = 0.0, 0
    for i, (h, run) in enumerate(zip(model.history, runs)):
        assert h["iteration"] == i and h["dropped_samples"] == 0
        assert run.x.shape == (C, S, T + 1, 2)
        totals = cost.total(run.x, run.u)  # (C, S), independent of the sampler's accounting
        np.testing.assert_allclose(h["cost"], totals.mean(axis=1), rtol=1e-9)
        assert h["cost_mean"] == pytest.approx(totals.mean(), rel=1e-9)
        kl, mult = np.asarray(h["kl"]), np.asarray(h["step_mult"])
        assert np.all(kl > 0) and np.all(kl <= 1.1 * s.kl_step * mult * (1 + 1e-9))
        assert np.all(np.asarray(h["eta"]) > 0) and np.all(np.isfinite(h["eta"]))
        assert np.all((s.min_step_mult <= mult) & (mult <= s.max_step_mult))
        assert h["num_timesteps"] - prev_steps == C * S * T  # model-free: only the samples
        assert np.isfinite(h["policy_loss"]) and h["policy_loss"] >= 0
        parts = [h[k] for k in ("sampling_s", "dynamics_s", "policy_linearization_s",
                                "c_step_s", "s_step_s")]
        assert all(p > 0 for p in parts)
        assert h["iteration_s"] == pytest.approx(sum(parts), rel=1e-12)
        assert h["iteration_s"] <= h["wall_s"] - prev_wall
        prev_wall, prev_steps = h["wall_s"], h["num_timesteps"]
    assert model.history[0]["step_mult"] == [1.0, 1.0]  # no previous model to compare with yet


def test_num_timesteps_is_the_sampled_transitions(trained):
    env, model, seen, _, _ = trained
    # model-free: every transition is a sampled rollout (2 iterations x 2 conditions x 3 x T);
    # the pendulum's compiled rollouts bypass step_state, so the independent count is the
    # samples' shape, and no step_state row was spent elsewhere
    assert model.num_timesteps == 2 * 2 * 3 * T
    assert seen.rows_evaluated == 0


def test_predict_runs_the_network_alone_batched(trained):
    env, model, _, _, _ = trained
    obs = np.stack([env.unwrapped.observation(np.array([a, 0.3])) for a in (0.5, 1.5, 2.5)])
    a, state = model.predict(obs)
    assert a.shape == (3, 1) and state is None and np.all(np.abs(a) <= 5.0)
    np.testing.assert_allclose(a[:, 0], [model.predict(o)[0][0] for o in obs], atol=1e-6)
    with pytest.raises(ValueError, match="observation"):
        model.predict(np.zeros(5))


def test_evaluate_policy_and_callbacks():
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < 1

    model = MDGPS(make_env(), CONDS, seed=1, **{**SMALL, "iterations": 3})
    model.learn(callback=Stop())
    assert len(model.history) == 1  # the callback stopped after the first iteration
    mean, _ = evaluate_policy(model, make_env(), n_eval_episodes=2)
    assert np.isfinite(mean)


def test_seed_reproduces_the_run():
    a = MDGPS(make_env(), CONDS, seed=5, **{**SMALL, "iterations": 1}).learn()
    b = MDGPS(make_env(), CONDS, seed=5, **{**SMALL, "iterations": 1}).learn()
    c = MDGPS(make_env(), CONDS, seed=6, **{**SMALL, "iterations": 1}).learn()
    obs = np.array([[0.0, 1.0, 0.5]])
    assert a.predict(obs)[0] == b.predict(obs)[0]
    assert a.history[0]["cost"] == b.history[0]["cost"] != c.history[0]["cost"]


def test_checkpoint_and_save_load_in_a_fresh_process(trained, tmp_path):
    env, model, _, ckpt, _ = trained
    assert ckpt.exists()  # written after every iteration
    path = model.save(tmp_path / "policy")
    obs = np.array([[np.cos(a), np.sin(a), 0.2] for a in np.linspace(0, 6, 7)])
    np.save(tmp_path / "obs.npy", obs)
    expected, _ = model.predict(obs)
    code = textwrap.dedent(f"""
        import json, numpy as np
        from gpslab.algos import MDGPS
        m = MDGPS.load({str(path)!r})
        a, _ = m.predict(np.load({str(tmp_path / 'obs.npy')!r}))
        print(json.dumps(dict(a=a.tolist(), n=len(m.history), env=m.env_id)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    np.testing.assert_array_equal(np.array(got["a"], dtype=np.float32), expected)
    assert got["n"] == 2 and got["env"] == "gpslab/Pendulum-track-state-v0"
    loaded = MDGPS.load(ckpt, env=make_env())  # the checkpoint is a policy file too
    np.testing.assert_array_equal(loaded.predict(obs)[0], expected)


def test_truncated_or_edited_files_are_refused(trained, tmp_path):
    from safetensors.numpy import load_file, save_file

    _, model, _, _, _ = trained
    path = model.save(tmp_path / "policy")
    data = path.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError):
        MDGPS.load(tmp_path / "cut.safetensors")
    # a weight of the wrong shape under the right name
    from safetensors import safe_open

    with safe_open(str(path), "numpy") as f:
        meta = f.metadata()
    arrays = load_file(str(path))
    name = next(k for k in arrays if k.startswith("policy.") and arrays[k].ndim == 2)
    arrays[name] = arrays[name][:, :-1].copy()
    save_file(arrays, str(tmp_path / "edited.safetensors"), metadata=meta)
    with pytest.raises(PolicyFileError, match=name.split(".")[-1].split("_")[0]):
        MDGPS.load(tmp_path / "edited.safetensors")


def test_a_policy_is_checked_against_the_env_it_is_loaded_with(trained, tmp_path):
    """Another env: its sizes are checked (an error naming them), another id of the same sizes
    is said (a warning: a transfer may be meant)."""
    _, model, _, _, _ = trained
    path = model.save(tmp_path / "policy")
    with pytest.raises(PolicyFileError, match="observations have 4 entries, the saved policy "
                                              "takes 3"):
        MDGPS.load(path, env=gymnasium.make("InvertedPendulum-v5"))
    with pytest.raises(PolicyFileError, match="12 controls, the saved policy 1"):
        MDGPS.load(path, env=gymnasium.make("gpslab/SUPERball-MJCF-v0"))
    with pytest.warns(UserWarning, match="trained on 'gpslab/Pendulum-track-state-v0', the env "
                                         "given is 'Pendulum-v1'"):
        other = MDGPS.load(path, env=gymnasium.make("Pendulum-v1"))
    obs = np.array([[0.0, 1.0, 0.3]])
    np.testing.assert_allclose(other.policy.act(obs), model.policy.act(obs))


def test_trajopt_variant_improves_the_cost_without_a_network():
    model = MDGPS(make_env(), CONDS, seed=0, **{**SMALL, "variant": "trajopt", "iterations": 6})
    model.learn()
    costs = [h["cost_mean"] for h in model.history]
    # sampled (real) costs fall every iteration: the fitted dynamics and the KL-bounded steps
    # predict the real system well enough
    assert np.all(np.diff(costs) < 0) and costs[-1] < 0.8 * costs[0]
    assert "policy_loss" not in model.history[-1]


def test_bad_settings_and_conditions_are_named():
    with pytest.raises(ValueError, match="kl_step"):
        MDGPS(make_env(), CONDS, kl_step=-1)
    with pytest.raises(ValueError, match="conditions"):
        MDGPS(make_env(), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="on_policy"):
        MDGPS(make_env(), CONDS, variant="trajopt", on_policy=True)


def test_a_failed_c_step_keeps_the_reference_and_says_so(monkeypatch):
    """Fault injection: the C-step of condition 1 finds no eta (CStepError) in iteration 1.
    The iteration goes on, that condition keeps its reference (the network's linearisation:
    its S-step targets are the network itself), the log and a warning name it."""
    from gpslab.algos.mdgps import algorithm
    from gpslab.algos.mdgps.traj_opt import CStepError, c_step

    calls = {"n": 0}

    def flaky(info, ref, epsilon, *, eta=1.0, condition=0, **kw):
        calls["n"] += 1
        if condition == 1 and calls["n"] > 2:
            raise CStepError(f"condition {condition}: Q_uu is not positive definite at time "
                             "step 3 (injected)")
        return c_step(info, ref, epsilon, eta=eta, condition=condition, **kw)

    monkeypatch.setattr(algorithm, "c_step", flaky)
    model = MDGPS(make_env(), CONDS, seed=0, **SMALL)
    with pytest.warns(RuntimeWarning, match="iteration 1: condition 1: .*keeps its reference"):
        model.learn()
    first, second = model.history
    assert first["c_step_kept_reference"] == [] and second["c_step_kept_reference"] == [1]
    assert second["kl"][1] == 0.0 and second["kl"][0] > 0.0
    assert np.all(np.isfinite(model.controllers[1].K))


@pytest.mark.slow
def test_pendulum_experiment_reaches_the_success_bar(tmp_path):
    """The thesis-setting experiment (RRT plans -> iLQR -> MDGPS), small: 3 of its conditions,
    4 iterations. The network alone, through predict, brings >= 90 % of 10 held-out starts in
    the same range (their own seed, never a training condition) upright."""
    import os

    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "gpslab.scripts.train", "experiment=pendulum_mdgps",
                    "seed=0", "conditions=[[1.37,0.0],[1.57,0.0],[1.77,0.0]]",
                    "evaluation.low=[1.37,0.0]", "evaluation.high=[1.77,0.0]",
                    "evaluation.starts=10", "algo.iterations=4", "output.plots=false",
                    "verbose=0", f"hydra.run.dir={run}"], check=True, cwd=tmp_path,
                   env=dict(os.environ, MUJOCO_GL="egl"), capture_output=True, timeout=900)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["held_out_starts"] == 10
    assert summary["held_out_success"] >= 0.9, summary["held_out_success"]
    # honest accounting: the planners' and iLQR's transitions are in the total
    assert summary["transitions"] > summary["sampled_transitions"] == 4 * 3 * 5 * 180


@pytest.mark.slow
def test_model_free_experiment_reaches_the_bar_within_its_budget(tmp_path):
    """The model-free experiment as configured (no planner, no derivatives: 9 conditions x 3
    samples x 9 iterations = 43,740 transitions, under the 46k budget) on a seed and held-out
    starts no issue names: the network kept by its training-condition score brings >= 90 % of
    the held-out starts upright."""
    import os

    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                    "experiment=pendulum_mdgps_modelfree", "seed=4", "evaluation.seed=4242",
                    "output.plots=false", "threads=1", "verbose=0", f"hydra.run.dir={run}"],
                   check=True, cwd=tmp_path, env=dict(os.environ, MUJOCO_GL="egl"),
                   capture_output=True, timeout=900)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["transitions"] == summary["sampled_transitions"] == 9 * 3 * 9 * 180
    assert summary["best_held_out_success"] >= 0.9, summary
    # the kept network is the one the log names, chosen on the training conditions
    log = list(csv.DictReader((run / "progress.csv").open()))
    best = int(float(log[-1]["eval/best_iteration"]))
    scores = [(float(r["eval/train_success"]), -float(r["eval/train_cost"])) for r in log]
    assert scores[best] == max(scores)
