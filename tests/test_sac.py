"""SAC (stable-baselines3) as gpslab's off-policy direct-policy-search baseline: the algorithm
contract (registry, settings, summary, save/load, checkpoint with the replay buffer, resume),
its zip loads without unpickling anything, bad files are refused; it learns (slow)."""

import io
import json
import zipfile

import gymnasium
import numpy as np
import pytest
import torch

import gpslab  # noqa: F401
from gpslab.algos import PPO, SAC, SACSettings
from gpslab.algos.registry import get_algorithm
from gpslab.reports.episodes import run_episode
from gpslab.serialization import PolicyFileError

TINY = dict(net_arch=(32, 32), batch_size=64, learning_starts=100, eval_freq=0,
            checkpoint_freq=0)


def _env():
    return gymnasium.make("Pendulum-v1")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A SAC after 400 env steps (300 gradient steps) with a checkpoint, and its policy zip."""
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("sac")
    env = _env()
    model = SAC(env, seed=2, checkpoint=folder / "checkpoint.zip",
                **{**TINY, "checkpoint_freq": 200}).learn(400)
    return env, model, model.save(folder / "policy"), folder / "checkpoint.zip"


def test_sac_follows_the_algorithm_contract(trained):
    env, model, path, _ = trained
    assert get_algorithm("sac") is SAC
    s = model.summary()
    assert s["env_steps"] == model.num_timesteps == 400
    assert s["iterations"] == 300  # one gradient step per env step after the 100 random ones
    assert model.progress() == {"done": 400, "total": 1_000_000, "unit": "env_steps",
                                "env_steps": 400}
    with pytest.raises(ValueError, match="ent_coef"):
        SACSettings(ent_coef=0.0)
    with pytest.raises(ValueError, match="gradient_steps"):
        SACSettings(gradient_steps=-2)


def test_zip_predicts_as_the_trained_model_without_unpickling(trained, monkeypatch):
    env, model, path, _ = trained
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    # gpslab never reads SB3's pickled 'data' member: make reading it fail loudly
    real_read = zipfile.ZipFile.read

    def guarded(self, name, *a, **k):
        assert name != "data", "SAC.load read SB3's pickled data member"
        return real_read(self, name, *a, **k)

    monkeypatch.setattr(zipfile.ZipFile, "read", guarded)
    loaded = SAC.load(path, env=env)
    np.testing.assert_array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    assert loaded.num_timesteps == 400 and loaded.model is None
    with pytest.raises(RuntimeError, match="loaded for inference"):
        loaded.learn(10)


def test_foreign_and_tampered_files_are_refused(trained, tmp_path):
    env, model, path, _ = trained
    ppo = PPO(env, n_envs=1, n_steps=64, batch_size=64, eval_freq=0, checkpoint_freq=0)
    ppo_path = ppo.save(tmp_path / "ppo")
    with pytest.raises(PolicyFileError, match="'gpslab-ppo' file, not 'gpslab-sac'"):
        SAC.load(ppo_path, env=env)
    with pytest.raises(PolicyFileError, match="'gpslab-sac' file, not 'gpslab-ppo'"):
        PPO.load(path, env=env)
    # policy.pth replaced by a pickle that would run code
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(evil, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "policy.pth":
                buf = io.BytesIO()
                torch.save({"x": print}, buf)  # a callable: not a plain tensor file
                data = buf.getvalue()
            dst.writestr(name, data)
    with pytest.raises(PolicyFileError, match="not a plain tensor file"):
        SAC.load(evil, env=env)
    # a Pendulum policy on an env with another observation shape
    other = gymnasium.make("gpslab/Pendulum-track-state-v0", time_feature=True)
    with pytest.warns(UserWarning, match="trained on 'Pendulum-v1'"), \
            pytest.raises(PolicyFileError, match="observation space"):
        SAC.load(path, env=other)


def test_checkpoint_holds_the_replay_buffer_and_resumes(trained, tmp_path):
    env, model, _, ckpt = trained
    with zipfile.ZipFile(ckpt) as zf:
        assert {"replay_buffer.npz", "actor.optimizer.pth", "critic.optimizer.pth",
                "ent_coef_optimizer.pth"} <= set(zf.namelist())
        meta = json.loads(zf.read("gpslab.json"))
    assert meta["results"]["training"]["buffer_pos"] == 400
    resumed = SAC.resume(ckpt, env=env, checkpoint=tmp_path / "next.zip")
    rb, rb0 = resumed.model.replay_buffer, model.model.replay_buffer
    for k in ("observations", "next_observations", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(rb, k)[:400], getattr(rb0, k)[:400])
    assert rb.pos == 400 and resumed.model._n_updates == 300
    assert float(resumed.model.log_ent_coef) == float(model.model.log_ent_coef)
    a0 = model.model.actor.optimizer.state_dict()["state"]
    a1 = resumed.model.actor.optimizer.state_dict()["state"]
    torch.testing.assert_close(a1[0]["exp_avg"], a0[0]["exp_avg"], rtol=0, atol=0)
    # the resumed model trains on from the whole buffer: no new random warm-up
    resumed.learn(50)
    assert resumed.num_timesteps == 450 and resumed.model._n_updates == 350
    assert resumed.model.replay_buffer.pos == 450
    again = SAC.resume(tmp_path / "next.zip", env=env)  # it kept checkpointing, buffer and all
    assert again.num_timesteps == 450 and again.model.replay_buffer.pos == 450


def test_tampered_replay_buffer_is_refused_and_the_checkpoint_kept(trained, tmp_path):
    env, _, _, ckpt = trained
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(ckpt) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "replay_buffer.npz":
                with np.load(io.BytesIO(data)) as npz:
                    arrays = {k: npz[k] for k in npz.files}
                arrays["rewards"] = arrays["rewards"][:-1]  # one row short
                buf = io.BytesIO()
                np.savez(buf, **arrays)
                data = buf.getvalue()
            dst.writestr(name, data)
    with pytest.raises(PolicyFileError, match="replay_buffer.npz: rewards"):
        SAC.resume(bad, env=env)
    obj = tmp_path / "object.zip"  # an object array (a pickle inside the npz)
    with zipfile.ZipFile(ckpt) as src, zipfile.ZipFile(obj, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "replay_buffer.npz":
                buf = io.BytesIO()
                np.savez(buf, observations=np.array([print], dtype=object))
                data = buf.getvalue()
            dst.writestr(name, data)
    with pytest.raises(PolicyFileError, match="not a plain array file"):
        SAC.resume(obj, env=env)
    single = tmp_path / "single.zip"  # one .npy array where the archive of arrays belongs
    with zipfile.ZipFile(ckpt) as src, zipfile.ZipFile(single, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "replay_buffer.npz":
                buf = io.BytesIO()
                np.save(buf, np.zeros(3))
                data = buf.getvalue()
            dst.writestr(name, data)
    with pytest.raises(PolicyFileError, match="not an .npz archive"):
        SAC.resume(single, env=env)
    assert SAC.resume(ckpt, env=env).num_timesteps == 400  # the good checkpoint untouched


@pytest.mark.slow
def test_small_run_learns_to_swing_up_faster_than_random():
    """Pendulum-v1, 3,000 env steps: SAC's held-out return rises well above its untrained
    policy's (about -1,200 to -1,500 from these resets)."""
    torch.set_num_threads(1)
    env = _env()
    seeds = range(100, 105)  # resets no training episode used
    model = SAC(env, seed=0, net_arch=(64, 64), eval_freq=0, checkpoint_freq=0)
    before = np.mean([run_episode(env, model, seed=s).ret for s in seeds])
    model.learn(3000)
    after = np.mean([run_episode(env, model, seed=s).ret for s in seeds])
    assert after > before + 300, (before, after)
