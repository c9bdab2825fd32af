"""Policy files: loading never runs code from the file; tampered or foreign files fail clearly."""

import json
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from safetensors.numpy import save_file

import gpslab  # noqa: F401
from gpslab.algos import ILQR
from gpslab.serialization import PolicyFileError, load_arrays, save_arrays


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only", horizon=40,
                         max_torque=5.0)
    model = ILQR(env, max_iter=5).learn()
    path = model.save(tmp_path_factory.mktemp("policy") / "p")
    return model, path


def _tampered(path, tmp_path, edit_meta=None, edit_arrays=None):
    arrays, meta = load_arrays(path, kind="ILQR")
    if edit_meta:
        meta = edit_meta(meta)
    if edit_arrays:
        arrays = edit_arrays(arrays)
    return save_arrays(tmp_path / "tampered", arrays, kind="ILQR", metadata=meta)


def test_round_trip_keeps_policy(saved):
    model, path = saved
    loaded = ILQR.load(path)
    assert loaded.env_id == "gpslab/Pendulum-track-state-v0"
    obs = np.array([0.1, 0.99, 0.3], dtype=np.float32)
    for t in (0, 10, 39, 45):
        a1, _ = model.predict(obs, state=np.array([t]))
        a2, _ = loaded.predict(obs, state=np.array([t]))
        assert np.array_equal(a1, a2)


def test_env_id_from_file_cannot_import_a_module(saved, tmp_path, monkeypatch):
    _, path = saved
    (tmp_path / "evilmod.py").write_text("import pathlib\npathlib.Path(__file__).with_name("
                                         "'ran').write_text('x')\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    def edit(meta):
        meta["env_id"] = "evilmod:gpslab/Pendulum-track-state-v0"
        return meta

    bad = _tampered(path, tmp_path, edit_meta=edit)
    with pytest.warns(UserWarning, match="not a gpslab env id"):
        model = ILQR.load(bad)
    assert "evilmod" not in sys.modules and not (tmp_path / "ran").exists()
    assert model.env is None  # loaded without an env: observations cannot be mapped...
    with pytest.raises(ValueError, match="no env"):
        model.predict(np.array([0.0, 1.0, 0.0]))
    a, _ = model.predict_state(np.array([1.0, 0.0]))  # ...but states can still be acted on
    assert np.all(np.abs(a) <= 5.0)


def test_path_like_env_kwargs_from_file_are_dropped(saved, tmp_path):
    _, path = saved
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")

    def edit(meta):
        meta["env_kwargs"]["xml_dir"] = str(victim)
        meta["env_kwargs"]["render_mode"] = "rgb_array"
        return meta

    with pytest.warns(UserWarning, match="not re-applied"):
        model = ILQR.load(_tampered(path, tmp_path, edit_meta=edit))
    assert model.env is not None and model.env.unwrapped.render_mode is None
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize("edit,match", [
    (lambda m: {**m, "hyperparameters": {**m["hyperparameters"], "log_dir": "/tmp/x"}},
     "unknown hyperparameters"),
    (lambda m: {**m, "hyperparameters": ["not", "a", "dict"]}, "expected form"),
    (lambda m: {**m, "results": {**m["results"], "cost": "x"}}, "do not fit"),
    (lambda m: {**m, "hyperparameters": {**m["hyperparameters"], "max_iter": 0}}, "max_iter"),
])
def test_tampered_metadata_raises_policy_file_error(saved, tmp_path, edit, match):
    _, path = saved
    with pytest.raises(PolicyFileError, match=match):
        ILQR.load(_tampered(path, tmp_path, edit_meta=edit))


@pytest.mark.parametrize("edit", [
    lambda a: {**a, "K": a["K"][:-1]},                       # inconsistent shapes
    lambda a: {**a, "u_bar": np.full_like(a["u_bar"], np.nan)},  # NaN
    lambda a: {k: v for k, v in a.items() if k != "k"},          # missing array
])
def test_tampered_arrays_raise_policy_file_error(saved, tmp_path, edit):
    _, path = saved
    with pytest.raises(PolicyFileError):
        ILQR.load(_tampered(path, tmp_path, edit_arrays=edit))


def test_foreign_and_corrupt_files(tmp_path, saved):
    _, path = saved
    text = tmp_path / "notes.safetensors"
    text.write_text("hello")
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": np.zeros(3)}, str(foreign))
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[:-40])
    for f, match in [(text, "not a readable"), (foreign, "not a gpslab policy"),
                     (truncated, "not a readable"), (tmp_path / "missing", "does not exist")]:
        with pytest.raises(PolicyFileError, match=match):
            ILQR.load(f)
    traj = save_arrays(tmp_path / "traj", {"x": np.zeros((2, 2)), "u": np.zeros((1, 1))},
                       kind="Trajectory", metadata={"dt": 0.01})
    with pytest.raises(PolicyFileError, match="holds a 'Trajectory'"):
        ILQR.load(traj)


def test_failed_save_keeps_the_earlier_file(saved, tmp_path):
    model, path = saved
    target = tmp_path / "keep.safetensors"
    model.save(target)
    before = target.read_bytes()
    with pytest.raises(TypeError):
        save_arrays(target, {"bad": np.array([object()])}, kind="ILQR")
    with pytest.raises(ValueError):
        save_arrays(target, {"x": np.zeros(2)}, kind="ILQR", metadata={"v": float("nan")})
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.safetensors"]  # no temp files
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert json.loads(json.dumps(load_arrays(target)[1]))  # metadata is plain JSON


@pytest.mark.parametrize("key,change,message", [
    ("K", {"dtype": "I64"}, "array 'K' has dtype int64, expected float64"),
    ("x_bar", {"dtype": "F32", "shape": [82, 2]}, "array 'x_bar' has dtype float32"),
    ("k", {"shape": [20, 2]}, "inconsistent shapes"),
])
def test_edited_headers_are_refused(saved, tmp_path, key, change, message):
    """The bytes stay, only what the header says they are changes: before this check an I64
    header on the gains loaded and gave gains of about 1e18."""
    from conftest import edit_header  # tests/ is on sys.path

    _, path = saved
    bad = tmp_path / "edited.safetensors"
    edit_header(path, bad, key, **change)
    with pytest.raises(PolicyFileError, match=message):
        ILQR.load(bad)


def test_edited_plan_file_is_refused(tmp_path):
    from conftest import edit_header  # tests/ is on sys.path

    from gpslab.trajectory import Trajectory

    path = Trajectory(np.zeros((11, 2)), np.ones((10, 1)), 0.01, {}).save(tmp_path / "plan")
    assert np.array_equal(Trajectory.load(path).u, np.ones((10, 1)))
    bad = tmp_path / "bad.safetensors"
    edit_header(path, bad, "u", dtype="I64")
    with pytest.raises(PolicyFileError, match="'u' must be a float64 matrix, got int64"):
        Trajectory.load(bad)


def test_a_write_interrupted_midway_keeps_the_earlier_file(tmp_path):
    """The one atomic writer every saver uses (policies, plans, checkpoints, PPO zips): a
    half-written temporary file never replaces the good one, and is removed."""
    from gpslab.serialization import atomic_write

    target = tmp_path / "checkpoint.zip"
    target.write_bytes(b"the good file")
    with pytest.raises(KeyboardInterrupt), atomic_write(target, suffix=".tmp.zip") as tmp:
        tmp.write_bytes(b"half a fi")
        raise KeyboardInterrupt  # e.g. Ctrl-C in the middle of the write
    assert target.read_bytes() == b"the good file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.zip"]
    with atomic_write(target) as tmp:
        tmp.write_bytes(b"the new file")
    assert target.read_bytes() == b"the new file"
