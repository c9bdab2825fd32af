"""PPO (stable-baselines3) as gpslab's direct-policy-search baseline: one of the algorithms of
the common contract (registry, settings, progress, summary, save/load, checkpoint/resume), it
learns, its zip loads in a fresh process without unpickling anything, bad files are refused."""

import csv
import io
import json
import os
import pickle
import subprocess
import sys
import zipfile

import gymnasium
import numpy as np
import pytest
import torch

import gpslab  # noqa: F401
from gpslab.algos import PPO
from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.ppo import META_NAME, ConditionResets
from gpslab.algos.registry import get_algorithm
from gpslab.reports.episodes import Evaluation, evaluate, run_episode
from gpslab.serialization import PolicyFileError
from gpslab.validation import wrap_angle

# balancing near upright: a task small PPO runs learn reliably
ENV = dict(horizon=100, max_torque=5.0, cost="intermediate")
STARTS = [{"state": [2.9 + d, 0.0]} for d in (-0.3, 0.0, 0.3)]
SMALL = dict(n_envs=2, n_steps=512, batch_size=256, n_epochs=10, gamma=0.98, eval_freq=0,
             checkpoint_freq=0)
# the task's own measure on starts PPO never trained from (the training range, their own seed)
HELD_OUT = Evaluation.from_dict({"starts": 10, "low": [2.6, 0.0], "high": [3.2, 0.0],
                                 "seed": 7, "angle_tol": 0.1, "speed_tol": 0.5})


def _env(**kw):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", **{**ENV, **kw})


def _mean_return(env, model):
    return float(np.mean([run_episode(env, model, options=o).ret for o in STARTS]))


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A PPO after one update (1024 env steps) and its policy zip: what the file tests need."""
    torch.set_num_threads(1)
    env = _env()
    model = PPO(env, reset_options=STARTS, seed=3, **SMALL).learn(total_timesteps=1024)
    path = model.save(tmp_path_factory.mktemp("ppo") / "policy")
    return env, model, path


def test_ppo_follows_the_algorithm_contract(saved):
    env, model, _ = saved
    assert get_algorithm("ppo") is PPO and isinstance(model, BaseAlgorithm)
    assert (PPO.checkpoint_file, PPO.progress_unit) == ("checkpoint.zip", "env_steps")
    assert model.progress() == {"done": 1024, "total": 1_000_000, "unit": "env_steps",
                                "env_steps": 1024}
    assert model.get_env() is model.model.get_env()  # the training copies, through the base
    assert model.env_id == "gpslab/Pendulum-track-state-v0" and model.env_kwargs["horizon"] == 100
    with pytest.raises(ValueError, match="seed must be an integer"):
        PPO(env, seed=1.5, **SMALL)
    with pytest.raises(ValueError, match="reset_options must be a non-empty list of dicts"):
        PPO(env, reset_options=[[2.9, 0.0]], **SMALL)


def test_summary_counts_the_updates_itself():
    torch.set_num_threads(1)
    model = PPO(_env(), reset_options=STARTS, seed=1, **SMALL)
    model.learn(total_timesteps=1024).learn(total_timesteps=2048)
    s = model.summary()
    assert s["iterations"] == 3 and s["env_steps"] == 3072 and s["horizon"] == 100
    # SB3's own counter (one per epoch) agrees
    assert model.model._n_updates == 3 * SMALL["n_epochs"]
    assert s["final_cost"] == pytest.approx(-s["train_return_mean"])


def test_training_episodes_take_the_settings_horizon():
    model = PPO(_env(horizon=100), horizon=60, **SMALL)
    copies = model.get_env().venv.envs  # VecNormalize around the DummyVecEnv
    assert [c.unwrapped.horizon for c in copies] == [60, 60]
    assert model.horizon == 60 and model.env_kwargs["horizon"] == 60
    assert PPO(_env(horizon=100), **SMALL).horizon == 100  # None: the env's own


def test_an_env_without_the_simulator_interface_trains():
    model = PPO("MountainCarContinuous-v0", n_envs=1, n_steps=64, batch_size=64, n_epochs=1,
                eval_freq=0, checkpoint_freq=0, seed=0)
    assert model.sim is None and model.horizon is None
    assert model.learn(total_timesteps=64).num_timesteps == 64


def test_from_config_builds_what_gps_train_runs(tmp_path):
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=["experiment=pendulum_mdgps", "algo=ppo",
                                          "algo.n_envs=2", "seed=4"])
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=50, max_torque=5.0)
    model = PPO.from_config(cfg, env, run_dir=tmp_path)
    assert model.reset_options == [{"state": list(x)} for x in cfg.conditions]
    assert model.checkpoint == tmp_path / "checkpoint.zip" and model.log_dir == str(tmp_path)
    assert model.seed == 4 and model.settings.n_envs == 2
    assert model.horizon == 180 and model._copy_kwargs["horizon"] == 180  # algo.horizon wins


@pytest.mark.slow
def test_small_run_learns():
    """Measured against the same policy untrained, evaluated the same way: the return from the
    training starts and the task's cost from held-out starts (untrained, the pendulum falls
    from every start; trained, it is held near upright)."""
    torch.set_num_threads(1)
    env = _env()
    model = PPO(env, reset_options=STARTS, seed=3, **SMALL)
    before, before_cost = _mean_return(env, model), evaluate(env, model, HELD_OUT)["mean_cost"]
    model.learn(total_timesteps=30_000)
    after, after_cost = _mean_return(env, model), evaluate(env, model, HELD_OUT)["mean_cost"]
    assert model.num_timesteps == 30_720  # SB3's count: whole rollouts of 2 x 512 steps
    assert before < -100  # the untrained policy does not solve the task
    assert after > 0.1 * before, (before, after)  # 90 % of the cost gone from the starts
    assert after_cost < 0.05 * before_cost, (before_cost, after_cost)  # and from new ones


def test_same_seed_same_run():
    torch.set_num_threads(1)
    a = PPO(_env(), reset_options=STARTS, seed=5, **SMALL).learn(total_timesteps=1024)
    b = PPO(_env(), reset_options=STARTS, seed=5, **SMALL).learn(total_timesteps=1024)
    c = PPO(_env(), reset_options=STARTS, seed=6, **SMALL).learn(total_timesteps=1024)
    wa, wb, wc = (torch.cat([p.flatten() for p in m.policy.parameters()]) for m in (a, b, c))
    assert torch.equal(wa, wb) and not torch.equal(wa, wc)


def test_condition_resets_draw_only_the_given_options():
    env = ConditionResets(_env(), STARTS)
    seen = {round(float(env.reset(seed=s)[1]["state"][0]), 6) for s in range(30)}
    assert seen == {round(float(wrap_angle(o["state"][0])), 6) for o in STARTS}
    again = [float(env.reset(seed=4)[1]["state"][0]) for _ in range(2)]
    assert again[0] == again[1]  # the draw is seeded by reset(seed=...)
    x, _ = env.reset(options={"state": [0.5, 0.1]})  # explicit options win
    assert np.allclose(env.unwrapped.get_state(), [0.5, 0.1])
    with pytest.raises(ValueError, match="reset_options"):
        ConditionResets(_env(), [])


def test_zip_predicts_identically_in_a_fresh_process(saved):
    env, model, path = saved
    obs = np.array([[np.cos(a), np.sin(a), w] for a, w in [(1.2, 0.0), (2.0, -1.0), (3.1, 0.3)]],
                   dtype=np.float32)
    here = model.predict(obs)[0]
    code = ("import json, sys, numpy as np; from gpslab.algos import PPO; "
            "from stable_baselines3 import PPO as S; "
            "obs = np.array(json.loads(sys.argv[2]), dtype=np.float32); "
            "a = PPO.load(sys.argv[1]).predict(obs)[0]; "
            "b = S.load(sys.argv[1], device='cpu').predict(obs, deterministic=True)[0]; "
            "print(json.dumps([a.tolist(), b.tolist()]))")
    out = subprocess.run([sys.executable, "-c", code, str(path), json.dumps(obs.tolist())],
                         capture_output=True, text=True, check=True, timeout=300)
    ours, sb3 = (np.array(v) for v in json.loads(out.stdout.strip().splitlines()[-1]))
    assert np.array_equal(ours, here)
    assert np.array_equal(sb3, here)  # SB3's own loader reads the same zip


def _rewrite(path, dst, *, drop=(), replace=None):
    replace = replace or {}
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(dst, "w") as out:
        for name in src.namelist():
            if name in drop:
                continue
            out.writestr(name, replace.get(name, src.read(name)))
        for name, data in replace.items():
            if name not in src.namelist():
                out.writestr(name, data)
    return dst


class _Payload:
    """Unpickling this runs code (it would create the file ``marker``)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_pickle_payloads_are_refused_without_running(saved, tmp_path):
    _, _, path = saved
    marker = tmp_path / "ran"
    blob = pickle.dumps(_Payload(marker))
    # a pickle under every name a user might try, and inside the zip as policy.pth
    for name in ("policy.pkl", "policy.pt", "policy.zip", "policy.safetensors", "policy"):
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(PolicyFileError):
            PPO.load(tmp_path / name)
    bad = _rewrite(path, tmp_path / "evil.zip", replace={"policy.pth": blob})
    with pytest.raises(PolicyFileError, match="not a plain tensor file"):
        PPO.load(bad)
    assert not marker.exists()


def test_foreign_and_tampered_zips_are_refused(saved, tmp_path):
    env, _, path = saved
    sb3_only = _rewrite(path, tmp_path / "sb3.zip", drop=(META_NAME,))
    with pytest.raises(PolicyFileError, match="no gpslab.json"):
        PPO.load(sb3_only)
    meta = json.loads(zipfile.ZipFile(path).read(META_NAME))
    meta["format_version"] = 99
    newer = _rewrite(path, tmp_path / "newer.zip", replace={META_NAME: json.dumps(meta)})
    with pytest.raises(PolicyFileError, match="format version 99"):
        PPO.load(newer)
    # a tensor's dtype edited: float32 -> float64
    state = torch.load(io.BytesIO(zipfile.ZipFile(path).read("policy.pth")), weights_only=True)
    name = next(iter(state))
    state[name] = state[name].double()
    buf = io.BytesIO()
    torch.save(state, buf)
    f64 = _rewrite(path, tmp_path / "f64.zip", replace={"policy.pth": buf.getvalue()})
    with pytest.raises(PolicyFileError, match=f"tensor '{name}' is torch.float64"):
        PPO.load(f64)
    truncated = tmp_path / "trunc.zip"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(PolicyFileError):
        PPO.load(truncated)
    # an env whose observation space does not fit
    with pytest.raises(PolicyFileError, match="observation space has shape"), \
            pytest.warns(UserWarning, match="was trained on"):
        PPO.load(path, env=gymnasium.make("gpslab/SUPERball-MJCF-v0", obs="state"))


def test_predict_checks_the_observation_shape(saved):
    _, model, _ = saved
    with pytest.raises(ValueError, match=r"observation must have shape \(3,\)"):
        model.predict(np.zeros(2, dtype=np.float32))
    a, _ = model.predict(np.zeros((4, 3), dtype=np.float32))
    assert a.shape == (4, 1) and np.all(np.abs(a) <= 5.0)


def test_a_version_1_zip_loads_as_a_policy(saved, tmp_path):
    _, model, path = saved
    meta = json.loads(zipfile.ZipFile(path).read(META_NAME))
    old = {k: v for k, v in meta.items() if k != "hyperparameters"}
    old.update(format_version=1, settings=meta["hyperparameters"], train={"n_updates": 10})
    v1 = _rewrite(path, tmp_path / "v1.zip", replace={META_NAME: json.dumps(old)})
    obs = np.array([[np.cos(2.0), np.sin(2.0), 0.5]], dtype=np.float32)
    assert np.array_equal(PPO.load(v1).predict(obs)[0], model.predict(obs)[0])
    with pytest.raises(PolicyFileError, match="without training state"):
        PPO.resume(v1, env=_env())


def test_checkpoint_resumes_where_the_run_stopped(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    env, run = _env(), tmp_path / "run"
    ck, mid = run / "checkpoint.zip", tmp_path / "mid.zip"

    class KeepFirstCheckpoint(BaseCallback):  # the checkpoint as a kill after update 1 left it
        def _on_rollout_end(self) -> None:
            if ck.is_file() and not mid.exists():
                mid.write_bytes(ck.read_bytes())

        def _on_step(self) -> bool:
            return True

    model = PPO(env, reset_options=STARTS, seed=2, log_dir=run,
                **{**SMALL, "checkpoint_freq": 1024, "total_timesteps": 3072})
    model.results["learning_curve"] = [{"transitions": 0, "score": 1.5}]
    model.learn(total_timesteps=2048, callback=KeepFirstCheckpoint())
    back = PPO.resume(ck, env=env, log_dir=run)  # the end of learn(): every count as it was
    assert back.num_timesteps == 2048 and back.summary()["iterations"] == 2
    assert back.reset_options == STARTS and back.wall_time_s == model.wall_time_s
    assert back.results["learning_curve"] == [{"transitions": 0, "score": 1.5}]
    for a, b in zip(back.policy.parameters(), model.policy.parameters()):
        assert torch.equal(a, b)
    adam, adam_back = (m.policy.optimizer.state_dict()["state"] for m in (model, back))
    assert all(torch.equal(adam[i][k], adam_back[i][k]) for i in adam for k in adam[i])
    rms, rms_back = (m.get_env().ret_rms for m in (model, back))
    assert (rms_back.mean, rms_back.var, rms_back.count) == (rms.mean, rms.var, rms.count)

    first = PPO.resume(mid, env=env, checkpoint=tmp_path / "again.zip", log_dir=run)
    assert first.num_timesteps == 1024 and first.summary()["iterations"] == 1
    assert first.progress()["done"] == 1024 and 0 < first.wall_time_s < model.wall_time_s
    first.learn()  # up to total_timesteps: two more updates
    assert first.num_timesteps == 3072 and first.summary()["iterations"] == 3
    assert PPO.load(tmp_path / "again.zip").num_timesteps == 3072
    with (run / "progress.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # progress.csv continues after the checkpoint's row: none lost, none repeated
    assert [int(float(r["time/total_timesteps"])) for r in rows] == [1024, 2048, 3072]
    # SB3's epoch counter continues from the checkpoint's (1 update, then 1 more trained)
    assert rows[-1]["train/n_updates"] == str(2 * SMALL["n_epochs"])


def test_resume_refuses_policy_files_and_tampered_checkpoints(saved, tmp_path):
    env, model, path = saved
    with pytest.raises(PolicyFileError, match="without training state"):
        PPO.resume(path, env=env)
    ck = model.save_checkpoint(tmp_path / "ck.zip")
    assert PPO.resume(ck, env=env).summary()["iterations"] == 1
    adam = torch.load(io.BytesIO(zipfile.ZipFile(ck).read("policy.optimizer.pth")),
                      weights_only=True)
    adam["state"][0]["exp_avg"] = adam["state"][0]["exp_avg"][:1]
    buf = io.BytesIO()
    torch.save(adam, buf)
    bad = _rewrite(ck, tmp_path / "adam.zip", replace={"policy.optimizer.pth": buf.getvalue()})
    with pytest.raises(PolicyFileError, match="exp_avg of parameter 0 has shape"):
        PPO.resume(bad, env=env)
    with pytest.raises(PolicyFileError, match="without policy.optimizer.pth"):
        PPO.resume(_rewrite(ck, tmp_path / "no_adam.zip", drop=("policy.optimizer.pth",)),
                   env=env)
    meta = json.loads(zipfile.ZipFile(ck).read(META_NAME))
    meta["results"]["training"]["updates"] = "many"
    odd = _rewrite(ck, tmp_path / "odd.zip", replace={META_NAME: json.dumps(meta)})
    with pytest.raises(PolicyFileError, match="training state of the checkpoint is malformed"):
        PPO.resume(odd, env=env)
    marker = tmp_path / "ran"
    evil = _rewrite(ck, tmp_path / "evil.zip",
                    replace={"policy.optimizer.pth": pickle.dumps(_Payload(marker))})
    with pytest.raises(PolicyFileError, match="policy.optimizer.pth is not a plain tensor"):
        PPO.resume(evil, env=env)
    assert not marker.exists()
