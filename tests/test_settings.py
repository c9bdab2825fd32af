"""Settings records (gpslab.settings and every algorithm's settings module) and their paths to
the user: every ILQRSettings field validated with a message naming the key, JSON round trips,
the typed Hydra nodes registered from the dataclasses (a wrong type refused while Hydra
composes, naming the key, from the command line or a YAML file), every experiment composing
with every algorithm, and gps-train failing before any work.

References: the field lists and annotations of the dataclasses themselves (so a new field
without a case here fails), the YAML files read as plain YAML, ``json``, OmegaConf's node
classes, and the CLI run as a subprocess.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import types
import typing
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_module
from hydra.core.config_store import ConfigStore
from hydra.errors import ConfigCompositionException
from omegaconf import BooleanNode, FloatNode, IntegerNode, ListConfig, OmegaConf, StringNode

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.algos import ILQR
from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.algos.mdgps.settings import MDGPSSettings
from gpslab.algos.mpc_settings import MPCSettings
from gpslab.algos.planners.settings import RRTSettings, SSTSettings
from gpslab.algos.ppo_settings import PPOSettings
from gpslab.settings import check_bool, check_choice, check_float, check_int, schema_type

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


# ------------------------------------------------------------------- typed Hydra schema ----

#: (settings class, config group, registered node, the YAML file of the group that uses it)
REGISTERED = [
    (ILQRSettings, "algo", "ilqr_settings", "ilqr"),
    (MPCSettings, "algo", "mpc_settings", "mpc"),
    (MDGPSSettings, "algo", "mdgps_settings", "mdgps"),
    (PPOSettings, "algo", "ppo_settings", "ppo"),
    (RRTSettings, "init", "rrt_settings", "rrt"),
    (SSTSettings, "init", "sst_settings", "sst"),
]

#: a field's annotation (None stripped) -> the OmegaConf node class it must be stored as
NODE_OF = {int: IntegerNode, float: FloatNode, bool: BooleanNode, str: StringNode}


def _registered(group, name):
    return ConfigStore.instance().repo[group][f"{name}.yaml"].node


def _plain_type(tp):
    """``(T, optional)`` for ``T`` or ``T | None`` with T a primitive or a Literal of str;
    None for anything else (containers, mixed unions)."""
    args = typing.get_args(tp)
    optional = type(None) in args
    if optional:
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            return None
        tp = rest[0]
    if typing.get_origin(tp) is typing.Literal and all(isinstance(a, str) for a in
                                                        typing.get_args(tp)):
        tp = str
    return (tp, optional) if tp in NODE_OF else None


@pytest.mark.parametrize("cls,group,name,_", REGISTERED)
def test_registered_nodes_carry_the_fields_types(cls, group, name, _):
    import gpslab.configs  # noqa: F401  (registers the nodes)

    node = _registered(group, name)
    hints = typing.get_type_hints(cls)
    typed = 0
    for f in dataclasses.fields(cls):
        assert f.name in node, f.name
        child = node._get_node(f.name)
        plain = _plain_type(hints[f.name])
        if plain is not None:  # int / float / bool / str fields: that node type, not AnyNode
            tp, optional = plain
            assert type(child) is NODE_OF[tp], (f.name, type(child).__name__)
            assert child._is_optional() == optional, f.name
            typed += 1
        origin = typing.get_origin(hints[f.name])
        if origin is tuple:  # tuples of one element type: a typed list
            elem = typing.get_args(hints[f.name])[0]
            assert isinstance(child, ListConfig) and child._metadata.element_type is elem
        # the default is the dataclass's, as JSON would hold it
        value = OmegaConf.to_container(node, resolve=True)[f.name]
        if name != "mpc_settings" or f.name != "ilqr":
            assert value == cls().to_dict()[f.name], f.name
    assert typed >= len(dataclasses.fields(cls)) // 2  # most fields are plain numbers and flags


def test_mpc_inner_ilqr_node_is_typed_by_ilqr_settings():
    import gpslab.configs  # noqa: F401

    inner = _registered("algo", "mpc_settings").ilqr
    own = {"horizon", "max_iter", "init_value"}  # MPC sets them from window, iterations, init
    assert set(inner) == set(ILQRSettings.field_names()) - own
    assert type(inner._get_node("tol")) is FloatNode
    assert type(inner._get_node("second_order")) is BooleanNode
    assert OmegaConf.to_container(inner) == MPCSettings().ilqr


@pytest.mark.parametrize("tp,expected", [
    (int, int), (int | None, int | None), (typing.Literal["a", "b"], str),
    (typing.Literal["auto"] | bool, str | bool),
    (tuple[float, ...], list[float]), (tuple[float, float], list[float]),
    (tuple[int, ...] | None, list[int] | None),
    (float | tuple[float, ...], typing.Any),  # a number or a list: OmegaConf has no such union
    (tuple[tuple[float, ...], tuple[float, ...]] | None, list[typing.Any] | None),
    (dict[str, typing.Any] | None, dict[str, typing.Any] | None),
])
def test_schema_type_maps_annotations_to_what_omegaconf_checks(tp, expected):
    assert schema_type(tp) == expected


@pytest.mark.parametrize("overrides,key,value", [
    (["algo.max_iter=abc"], "algo.max_iter", "'abc'"),
    (["algo.max_iter=2.5"], "algo.max_iter", "'2.5'"),
    (["algo.horizon=abc"], "algo.horizon", "'abc'"),
    (["algo.tol=small"], "algo.tol", "'small'"),
    (["algo.second_order=maybe"], "algo.second_order", "'maybe'"),
    (["algo.native=3"], "algo.native", "'3'"),
    (["algo.step_thresholds=[0.1,x]"], "algo.step_thresholds[1]", "'x'"),
    (["algo=mpc", "algo.window=abc"], "algo.window", "'abc'"),
    (["algo=mpc", "algo.ilqr.tol=x"], "algo.ilqr.tol", "'x'"),
    (["algo=mdgps", "algo.hidden=[64,wide]"], "algo.hidden[1]", "'wide'"),
    (["algo=ppo", "algo.use_sde=often"], "algo.use_sde", "'often'"),
    (["algo=ppo", "algo.n_envs=null"], "algo.n_envs", "not Optional"),
    (["init=rrt", "init.max_iterations=many"], "init.max_iterations", "'many'"),
])
def test_wrong_type_on_the_command_line_is_refused_while_composing(overrides, key, value):
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        with pytest.raises(ConfigCompositionException) as exc:
            compose("train", overrides=overrides)
    text = f"{exc.value}\n{exc.value.__cause__}"
    assert f"full_key: {key}\n" in text + "\n", text
    assert value in text, text


def test_wrong_type_in_an_experiment_yaml_is_refused_while_composing(tmp_path):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "bad_type.yaml").write_text(
        "# @package _global_\nalgo:\n  max_iter: lots\n")
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        ok = compose("train", overrides=[f"hydra.searchpath=[file://{tmp_path}]"])
        assert ok.algo.max_iter == ILQRSettings().max_iter  # the search path alone changes nothing
        with pytest.raises(ConfigCompositionException) as exc:
            compose("train", overrides=[f"hydra.searchpath=[file://{tmp_path}]",
                                        "experiment=bad_type"])
    text = f"{exc.value}\n{exc.value.__cause__}"
    assert "full_key: algo.max_iter" in text and "'lots'" in text and "bad_type" in text, text


def test_schema_converts_what_it_can_and_the_settings_class_checks_the_rest():
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=["algo.tol=1", "algo.max_iter=7",
                                          "algo.lambda_schedule=linear"])
    algo = OmegaConf.to_container(cfg.algo)
    assert type(algo["tol"]) is float and algo["tol"] == 1.0  # an int for a float: converted
    assert type(algo["max_iter"]) is int
    algo.pop("name")
    with pytest.raises(ValueError, match=r"^algo\.lambda_schedule .*'linear'"):  # a choice
        ILQRSettings.from_dict(algo, where="algo.")


EXPERIMENTS = sorted(p.stem for p in (ROOT / "configs" / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_with_every_algorithm(experiment):
    from gpslab.algos.config import algo_settings

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        for algo, cls in (("ilqr", ILQRSettings), ("mdgps", MDGPSSettings),
                          ("mpc", MPCSettings), ("ppo", PPOSettings)):
            cfg = compose("train", overrides=[f"experiment={experiment}", f"algo={algo}"])
            assert cfg.algo.name == algo
            # another algorithm's keys the experiment sets are dropped, the rest build
            stand_in = types.SimpleNamespace(name=algo, settings_class=cls)
            s = algo_settings(cfg, stand_in)
            assert isinstance(s, cls)
            if "horizon" in yaml.safe_load((ROOT / "configs" / "experiment" /
                                            f"{experiment}.yaml").read_text()).get("algo", {}):
                assert s.horizon == cfg.algo.horizon  # the episode, for every algorithm


def test_an_experiment_for_mdgps_still_composes_for_ppo_and_keeps_its_task():
    from gpslab.algos.config import algo_settings

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        for experiment, foreign in (("superball", "continue_conditions"),
                                    ("pendulum_mdgps", "kl_step")):
            cfg = compose("train", overrides=[f"experiment={experiment}", "algo=ppo"])
            assert foreign in cfg.algo  # MDGPS's option is composed (the node is open) ...
            s = algo_settings(cfg, types.SimpleNamespace(name="ppo", settings_class=PPOSettings))
            assert not hasattr(s, foreign)  # ... and left out of PPO's settings
            assert s.horizon == cfg.algo.horizon == cfg.env.kwargs.horizon


# -------------------------------------------------------------------------------- gps-train ----


def _gps_train(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                           f"hydra.run.dir={tmp_path / 'run'}", *args],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)


@pytest.mark.parametrize("override,needles", [
    ("algo.horizon=0", ["algo.horizon", "0"]),
    ("algo.lambda_schedule=linear", ["algo.lambda_schedule", "'linear'"]),
    ("algo.bogus=1", ["algo.bogus"]),
    ("env.kwargs.dt=-0.01", ["env.kwargs", "dt", "-0.01"]),
])
def test_gps_train_bad_value_exits_2_with_one_line(tmp_path, override, needles):
    res = _gps_train(tmp_path, override)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "run" / "policy.safetensors").exists()


@pytest.mark.parametrize("override,key,value", [
    ("algo.max_iter=abc", "algo.max_iter", "'abc'"),
    ("algo.second_order=maybe", "algo.second_order", "'maybe'"),
])
def test_gps_train_wrong_type_is_refused_before_the_run_starts(tmp_path, override, key, value):
    res = _gps_train(tmp_path, override)
    assert res.returncode != 0
    assert f"full_key: {key}" in res.stderr and value in res.stderr, res.stderr[-2000:]
    assert "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "run").exists()  # refused while composing: not even a run folder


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
