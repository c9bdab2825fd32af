"""PPO (stable-baselines3) as gpslab's direct-policy-search baseline: it learns, its zip loads
in a fresh process without unpickling anything, bad files are refused, gps-train runs it."""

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
from gpslab.algos.ppo import META_NAME, ConditionResets
from gpslab.scripts.evaluation import run_episode
from gpslab.serialization import PolicyFileError
from gpslab.validation import wrap_angle

# balancing near upright: a task small PPO runs learn reliably (seeds 0-4 all went from about
# -326 to about -7 in 30k steps when this test was written)
ENV = dict(horizon=100, max_torque=5.0, cost="intermediate")
STARTS = [{"state": [2.9 + d, 0.0]} for d in (-0.3, 0.0, 0.3)]
SMALL = dict(n_envs=2, n_steps=512, batch_size=256, n_epochs=10, gamma=0.98, eval_freq=0,
             checkpoint_freq=0)


def _env(**kw):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", **{**ENV, **kw})


def _mean_return(env, model):
    return float(np.mean([run_episode(env, model, options=o).ret for o in STARTS]))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    env = _env()
    model = PPO(env, reset_options=STARTS, seed=3, **SMALL)
    before = _mean_return(env, model)
    model.learn(total_timesteps=30_000)
    path = model.save(tmp_path_factory.mktemp("ppo") / "policy")
    return env, model, before, path


def test_small_run_learns(trained):
    env, model, before, _ = trained
    after = _mean_return(env, model)
    # untrained, the pendulum falls (about -326); trained, it is held near upright
    assert after > 0.5 * before, (before, after)
    assert model.num_timesteps == 30_720  # SB3's count: whole rollouts of 2 x 512 steps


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


def test_zip_predicts_identically_in_a_fresh_process(trained):
    env, model, _, path = trained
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
                         capture_output=True, text=True, check=True, timeout=120)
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


def test_pickle_payloads_are_refused_without_running(trained, tmp_path):
    _, _, _, path = trained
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


def test_foreign_and_tampered_zips_are_refused(trained, tmp_path):
    env, _, _, path = trained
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
    with pytest.raises(PolicyFileError, match="observation space has shape"):
        PPO.load(path, env=gymnasium.make("gpslab/SUPERball-MJCF-v0", obs="state"))


def test_predict_checks_the_observation_shape(trained):
    _, model, _, _ = trained
    with pytest.raises(ValueError, match=r"observation must have shape \(3,\)"):
        model.predict(np.zeros(2, dtype=np.float32))
    a, _ = model.predict(np.zeros((4, 3), dtype=np.float32))
    assert a.shape == (4, 1) and np.all(np.abs(a) <= 5.0)
