"""Settings records (gpslab.settings, gpslab.algos.ilqr_settings) and their paths to the user:
every ILQRSettings field validated with a message naming the key, JSON round trips, the Hydra
node registered from the dataclass, and gps-train failing before any work with one line.

References: the field list of the dataclass itself (so a new field without a case here
fails), ``configs/algo/ilqr.yaml`` read as plain YAML, ``json``, and the CLI run as a
subprocess.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.algos import ILQR
from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.settings import check_bool, check_choice, check_float, check_int

ROOT = Path(__file__).resolve().parents[1]

#: field -> (a value of the wrong type, a value of the right type but out of range)
BAD = {
    "horizon": ("abc", 0),
    "init_value": ("two", []),
    "max_iter": ("100", 0),
    "tol": ("small", -1e-3),
    "tol_grad": (None, -1.0),
    "lambda_init": ("x", 0.0),
    "lambda_min": ("x", -1.0),
    "lambda_max": ([1.0], 0.0),
    "lambda_factor": ("x", 1.0),
    "lambda_schedule": (3, "linear"),
    "alphas": ("0.5", [0]),
    "armijo": ("x", 1),
    "step_thresholds": (0.5, [0.9, 0.1]),
    "derivatives": (1, "exact"),
    "fd_eps": ("x", 0),
    "second_order": ("yes", 1),
    "control_limits": (2, "soft"),
    "native": (1, "maybe"),
}


def test_every_field_has_a_bad_value_case():
    assert set(BAD) == set(ILQRSettings.field_names())
    assert ILQRSettings.field_names() == tuple(f.name for f in dataclasses.fields(ILQRSettings))


@pytest.mark.parametrize("key,kind", [(k, i) for k in BAD for i in (0, 1)])
def test_bad_field_raises_value_error_naming_the_key(key, kind):
    value = BAD[key][kind]
    with pytest.raises(ValueError) as exc:
        ILQRSettings(**{key: value})
    msg = str(exc.value)
    assert msg.startswith(key), msg
    # and through from_dict with a prefix (as gps-train builds it)
    with pytest.raises(ValueError, match=rf"^algo\.{key}"):
        ILQRSettings.from_dict({key: value}, where="algo.")


@pytest.mark.parametrize("kwargs,needles", [
    (dict(horizon="abc"), ["horizon", "'abc'"]),
    (dict(horizon=2.5), ["horizon", "2.5"]),
    (dict(horizon=True), ["horizon"]),
    (dict(max_iter=True), ["max_iter"]),
    (dict(second_order="yes"), ["second_order", "'yes'"]),
    (dict(native=1), ["native", "1"]),
    (dict(alphas=[0]), ["alphas[0]", "0"]),
    (dict(alphas=[1.0, 1.5]), ["alphas[1]", "1.5"]),
    (dict(alphas=[]), ["alphas"]),
    (dict(armijo=1), ["armijo", "1"]),
    (dict(step_thresholds=[0.9, 0.1]), ["step_thresholds", "0.9", "0.1"]),
    (dict(step_thresholds=[0.1, 0.5, 0.9]), ["step_thresholds"]),
    (dict(step_thresholds=[0.1, 1.5]), ["step_thresholds[1]"]),
    (dict(lambda_min=1.0, lambda_max=0.1), ["lambda_min", "lambda_max"]),
    (dict(lambda_init=1.0, lambda_max=0.1), ["lambda_init", "0.1"]),
    (dict(lambda_init=1e-12), ["lambda_init"]),
    (dict(tol=float("nan")), ["tol", "nan"]),
    (dict(lambda_max=float("inf")), ["lambda_max", "inf"]),
    (dict(init_value=[1.0, "a"]), ["init_value[1]", "'a'"]),
    (dict(derivatives="Analytic"), ["derivatives"]),
])
def test_specific_bad_values(kwargs, needles):
    with pytest.raises(ValueError) as exc:
        ILQRSettings(**kwargs)
    for needle in needles:
        assert needle in str(exc.value), (needle, str(exc.value))


def test_values_are_normalised():
    s = ILQRSettings(horizon=137.0, init_value=np.array([1, 2]), alphas=[0.25, 1, 0.5],
                     step_thresholds=[0, 1], native=True,
                     derivatives="analytic", second_order=True)
    assert s.horizon == 137 and type(s.horizon) is int
    assert s.init_value == (1.0, 2.0)
    assert s.alphas == (1.0, 0.5, 0.25)  # largest first
    assert s.step_thresholds == (0.0, 1.0)
    assert s.derivatives == "env"  # "analytic" is the old name of "env"
    assert s.second_order is True
    assert ILQRSettings(derivatives="analytic") == ILQRSettings(derivatives="env")
    assert ILQRSettings().horizon is None


def test_settings_are_frozen_and_replace_validates():
    s = ILQRSettings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.tol = 1.0
    assert s.replace(max_iter=5).max_iter == 5 and s.max_iter == 100
    with pytest.raises(ValueError, match="^max_iter"):
        s.replace(max_iter=0)


def test_dict_round_trip_survives_json():
    for s in (ILQRSettings(), ILQRSettings(
            horizon=50, init_value=[1.0, -2.0], max_iter=7, tol=0.0, lambda_init=1e-3,
            lambda_min=1e-6, lambda_max=1e3, lambda_factor=2.5, lambda_schedule="quadratic",
            alphas=[1.0, 0.1], armijo=0.0, step_thresholds=(0.2, 0.8), derivatives="analytic",
            fd_eps=1e-6, second_order=True, control_limits="clamp", native=False)):
        d = s.to_dict()
        text = json.dumps(d, allow_nan=False)
        back = ILQRSettings.from_dict(json.loads(text))
        assert back == s
        assert back.to_dict() == d == json.loads(text)
        assert list(d) == list(ILQRSettings.field_names())


def test_unknown_keys_list_the_valid_ones():
    with pytest.raises(ValueError) as exc:
        ILQRSettings.from_dict({"bogus": 1, "max_iters": 3}, where="algo.")
    msg = str(exc.value)
    assert "algo.bogus" in msg and "algo.max_iters" in msg
    for name in ILQRSettings.field_names():
        assert repr(name) in msg
    with pytest.raises(TypeError):  # the constructor itself takes only the fields
        ILQRSettings(bogus=1)


def test_check_helpers_name_the_argument():
    assert check_int("n", 3.0) == 3 and check_int("n", None, optional=True) is None
    assert check_float("x", 2) == 2.0 and check_float("x", None, optional=True) is None
    assert check_bool("b", False) is False
    assert check_choice("c", True, ("auto", True, False)) is True
    for fn, args in ((check_int, ("n", "3")), (check_int, ("n", 0)), (check_int, ("n", 1.5)),
                     (check_float, ("x", "1")), (check_float, ("x", True)),
                     (check_float, ("x", 0.0)), (check_bool, ("b", 0)),
                     (check_choice, ("c", 1, ("auto", True, False))),
                     (check_choice, ("c", True, ("a", "b")))):
        kw = dict(low=0.0, low_open=True) if args == ("x", 0.0) else {}
        with pytest.raises(ValueError, match=f"^{args[0]} "):
            fn(*args, **kw)


def test_check_bool_accepts_numpy_bools():
    assert check_bool("b", np.False_) is False
    assert ILQRSettings(second_order=np.True_).second_order is True


# ------------------------------------------------------------------------------------ Hydra ----


def test_hydra_algo_node_is_the_dataclass_defaults_plus_the_yaml_overrides():
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train")
    algo = OmegaConf.to_container(cfg.algo, resolve=True)
    raw = yaml.safe_load((ROOT / "configs" / "algo" / "ilqr.yaml").read_text())
    overrides = {k: v for k, v in raw.items() if k != "defaults"}
    assert overrides == {"horizon": 137}  # the file overrides the horizon only
    assert raw["defaults"] == ["ilqr_settings", "_self_"]
    assert algo == {**ILQRSettings().to_dict(), "name": "ilqr", **overrides}
    # and the node builds the settings it describes
    s = ILQRSettings.from_dict({k: v for k, v in algo.items() if k != "name"}, where="algo.")
    assert s == ILQRSettings(horizon=137)


def test_hydra_override_reaches_the_node():
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=["algo.max_iter=5", "algo.alphas=[1.0,0.5]"])
    s = ILQRSettings.from_dict(
        {k: v for k, v in OmegaConf.to_container(cfg.algo).items() if k != "name"})
    assert s.max_iter == 5 and s.alphas == (1.0, 0.5)


# -------------------------------------------------------------------------------- gps-train ----


@pytest.mark.parametrize("override,needles", [
    ("algo.horizon=abc", ["algo.horizon", "'abc'"]),
    ("algo.second_order=maybe", ["algo.second_order", "'maybe'"]),
    ("env.kwargs.dt=-0.01", ["env.kwargs", "dt", "-0.01"]),
])
def test_gps_train_bad_value_exits_2_with_one_line(tmp_path, override, needles):
    run_dir = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                          f"hydra.run.dir={run_dir}", override],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert "Traceback" not in res.stderr + res.stdout
    assert not (run_dir / "policy.safetensors").exists()


def test_gps_train_env_kwarg_error_names_the_dotted_key(tmp_path):
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                          f"hydra.run.dir={tmp_path / 'run'}", "env.kwargs.dt=-0.01"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2
    assert "env.kwargs.dt" in res.stderr


def test_ilqr_rejects_unknown_and_bad_options_before_any_work():
    env = gymnasium.make("gpslab/Pendulum-track-state-v0")
    with pytest.raises(ValueError, match="bogus") as exc:
        ILQR(env, bogus=1)
    assert "valid keys" in str(exc.value)
    with pytest.raises(ValueError, match="^horizon .*'abc'"):
        ILQR(env, horizon="abc")
    with pytest.raises(ValueError, match="^tol "):
        ILQR(env, settings=ILQRSettings(max_iter=3), tol=-1.0)
    model = ILQR(env, settings=ILQRSettings(max_iter=3), tol=0.5)
    assert model.settings == ILQRSettings(max_iter=3, tol=0.5)
