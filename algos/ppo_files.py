"""The file format of :class:`gpslab.algos.PPO`: stable-baselines3's own zip plus one JSON
member, ``gpslab.json``, read without unpickling anything.

``write_zip`` lets SB3 write its zip (``data``, ``policy.pth``, ``policy.optimizer.pth``,
``pytorch_variables.pth``, so that ``stable_baselines3.PPO.load(path)`` works for users who
trust the file) and appends ``gpslab.json``: the metadata :meth:`BaseAlgorithm.save` builds
for every algorithm (class, hyperparameters, env id and kwargs, seed, env steps, results and,
in a checkpoint, ``results.training``) plus the format name and version and the observation and
action spaces. ``read_zip`` never reads ``data`` (SB3's loader unpickles it: a crafted zip runs
code there); it reads ``gpslab.json`` and the ``.pth`` members with
``torch.load(weights_only=True)`` (tensors and plain containers only). The policy is then
rebuilt from the metadata (:func:`build_policy`) and every tensor's name, dtype and shape is
checked against it (:func:`check_state_dict`); a checkpoint's Adam state is checked against the
policy's parameters (:func:`check_optimizer_state`).

Format versions: 2 (this one) stores the shared metadata layout; version-1 files (``settings``
and ``train`` keys, gpslab before the common algorithm base) load as policies.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.algos.ppo_settings import ACTIVATIONS
from gpslab.serialization import PolicyFileError, atomic_write

__all__ = ["FORMAT", "FORMAT_VERSION", "META_NAME", "OPTIMIZER_KEY", "build_policy",
           "check_optimizer_state", "check_spaces", "check_state_dict", "policy_kwargs",
           "read_zip", "space_from_meta", "space_meta", "write_zip"]

#: the member of the zip that gpslab reads (JSON), and its format name / version
META_NAME = "gpslab.json"
FORMAT = "gpslab-ppo"
FORMAT_VERSION = 2
#: the key of a checkpoint's optimizer state among the arrays :func:`read_zip` returns
OPTIMIZER_KEY = "train.optimizer"


# -- spaces and the policy the metadata describes ----------------------------------------------
def space_meta(space) -> dict[str, Any]:
    """A Box space as JSON: shape, dtype, bounds (``None`` for an unbounded coordinate)."""
    import gymnasium

    if not isinstance(space, gymnasium.spaces.Box):
        raise TypeError(f"PPO here supports Box spaces, got {type(space).__name__}")

    def bounds(values):
        return [float(v) if np.isfinite(v) else None
                for v in np.asarray(values, dtype=float).ravel()]

    return {"shape": list(space.shape), "dtype": str(space.dtype), "low": bounds(space.low),
            "high": bounds(space.high)}


def space_from_meta(meta: Any, what: str):
    """The Box space of :func:`space_meta`; ``ValueError`` naming ``what`` when malformed."""
    import gymnasium

    try:
        shape = tuple(int(s) for s in meta["shape"])
        dtype = np.dtype(str(meta["dtype"]))
        low = np.array([-np.inf if v is None else v for v in meta["low"]], dtype=float)
        high = np.array([np.inf if v is None else v for v in meta["high"]], dtype=float)
        low, high = low.reshape(shape), high.reshape(shape)
        if dtype.kind != "f":
            raise ValueError(f"dtype {dtype} is not a float type")
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{what} in {META_NAME} is malformed ({exc})") from None
    return gymnasium.spaces.Box(low.astype(dtype), high.astype(dtype), shape, dtype=dtype)


def policy_kwargs(s) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` of the architecture of settings ``s`` (``use_sde`` is SB3's
    own argument)."""
    import torch

    return {"net_arch": {"pi": list(s.net_arch), "vf": list(s.net_arch)},
            "activation_fn": getattr(torch.nn, ACTIVATIONS[s.activation]),
            "log_std_init": float(s.log_std_init)}


def build_policy(settings, obs_space, act_space):
    """SB3's ``ActorCriticPolicy`` with the architecture ``settings`` names (CPU)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    return ActorCriticPolicy(obs_space, act_space, lambda _: 0.0, use_sde=bool(settings.use_sde),
                             **policy_kwargs(settings)).to(torch.device("cpu"))


def check_spaces(env, obs_space, act_space) -> None:
    """``ValueError`` unless ``env``'s observation and action spaces have the saved shapes."""
    for name, saved, given in (("observation", obs_space, env.observation_space),
                               ("action", act_space, env.action_space)):
        if getattr(given, "shape", None) != saved.shape:
            raise ValueError(f"the policy's {name} space has shape {saved.shape}, the env's "
                             f"{getattr(given, 'shape', None)}")


def check_state_dict(state: Any, expected: dict) -> None:
    """``ValueError`` naming the first tensor whose name, dtype or shape is not the one of
    ``expected`` (the rebuilt policy's ``state_dict()``), or that holds NaN/inf."""
    import torch

    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError("policy.pth does not hold a dict of tensors")
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ValueError(f"policy.pth tensors do not fit the saved architecture (missing "
                         f"{missing}, unexpected {extra})")
    for name, want in expected.items():
        got = state[name]
        if got.dtype != want.dtype or tuple(got.shape) != tuple(want.shape):
            raise ValueError(f"tensor {name!r} is {got.dtype} {tuple(got.shape)}, expected "
                             f"{want.dtype} {tuple(want.shape)}")
        if not bool(torch.isfinite(got).all()):
            raise ValueError(f"tensor {name!r} holds NaN or inf")


def check_optimizer_state(state: Any, params: list) -> None:
    """``ValueError`` unless ``state`` is an optimizer ``state_dict()`` over exactly ``params``
    (the policy's parameters, in order) whose per-parameter tensors (Adam's moments) have the
    parameters' shapes and are finite."""
    import torch

    if not isinstance(state, dict) or set(state) != {"state", "param_groups"}:
        raise ValueError("policy.optimizer.pth is not an optimizer state")
    groups = state["param_groups"]
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        raise ValueError("policy.optimizer.pth: param_groups is not a list of dicts")
    ids = [i for g in groups for i in g.get("params", [])]
    if sorted(ids) != list(range(len(params))):
        raise ValueError(f"policy.optimizer.pth covers parameters {sorted(ids)}, the policy "
                         f"has {len(params)}")
    per_param = state["state"]
    if not isinstance(per_param, dict):
        raise ValueError("policy.optimizer.pth: state is not a dict")
    for i, entry in per_param.items():
        if i not in range(len(params)) or not isinstance(entry, dict):
            raise ValueError(f"policy.optimizer.pth: state of unknown parameter {i!r}")
        for key, value in entry.items():
            if not isinstance(value, torch.Tensor):
                continue
            if value.dim() > 0 and tuple(value.shape) != tuple(params[i].shape):
                raise ValueError(f"policy.optimizer.pth: {key} of parameter {i} has shape "
                                 f"{tuple(value.shape)}, the parameter "
                                 f"{tuple(params[i].shape)}")
            if not bool(torch.isfinite(value).all()):
                raise ValueError(f"policy.optimizer.pth: {key} of parameter {i} holds NaN or inf")


# -- the zip ----------------------------------------------------------------------------------
def write_zip(path: str | os.PathLike, sb3_model, meta: dict[str, Any]) -> Path:
    """SB3's zip of ``sb3_model`` plus ``gpslab.json`` (``meta`` with the format and the
    policy's spaces), atomically: a temporary file in the same folder, fsynced, then renamed
    over ``path``. Returns the path (suffix ``.zip``)."""
    policy = sb3_model.policy
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, **meta,
            "observation_space": space_meta(policy.observation_space),
            "action_space": space_meta(policy.action_space)}
    path = Path(path)
    path = path.with_suffix(".zip") if path.suffix != ".zip" else path
    with atomic_write(path, suffix=".tmp.zip") as tmp:
        sb3_model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as zf:
            zf.writestr(META_NAME, json.dumps(meta, indent=1, allow_nan=False))
    return path


def _load_tensors(raw: bytes, member: str, where: str) -> Any:
    """``torch.load(weights_only=True)`` of a zip member; ``PolicyFileError`` for anything that
    is not tensors in plain containers (a pickle with code is refused without running it)."""
    import torch

    try:
        return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (torch raises UnpicklingError, RuntimeError, ...)
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise PolicyFileError(f"{where}: {member} is not a plain tensor file, refused without "
                              f"running it ({type(exc).__name__}: {first})") from None


def _from_version_1(meta: dict[str, Any]) -> dict[str, Any]:
    """A version-1 header in the layout of version 2 (its ``train`` record is not a
    checkpoint of this version: such a file loads as a policy)."""
    out = {k: v for k, v in meta.items() if k not in ("settings", "train")}
    out["hyperparameters"] = meta.get("settings") or {}
    return out


def read_zip(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(arrays, meta)`` of a zip :func:`write_zip` wrote: the tensors of ``policy.pth`` by
    name (plus, for a checkpoint, the optimizer state under :data:`OPTIMIZER_KEY`) and the
    ``gpslab.json`` header; SB3's pickled ``data`` member is never read.

    Raises :class:`gpslab.serialization.PolicyFileError` (a ``ValueError``) for a missing file,
    one that is not a zip, a zip without ``gpslab.json`` (SB3's own zips), malformed or newer
    metadata, or ``.pth`` members that are not plain tensor files.
    """
    p, where = Path(path), repr(str(path))
    if not p.is_file():
        raise PolicyFileError(f"policy file {where} does not exist")
    if not zipfile.is_zipfile(p):
        raise PolicyFileError(f"{where} is not a zip file: PPO policies are the zips gpslab's "
                              "PPO.save writes")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            if META_NAME not in names:
                raise PolicyFileError(
                    f"{where} has no {META_NAME}: not written by gpslab's PPO. gpslab does not "
                    "read SB3's 'data' member (it is unpickled by SB3's loader and can run "
                    "code); load it with stable_baselines3.PPO.load only if you trust its "
                    "source")
            if "policy.pth" not in names:
                raise PolicyFileError(f"{where} has no policy.pth")
            raw_meta, raw_policy = zf.read(META_NAME), zf.read("policy.pth")
            raw_optimizer = (zf.read("policy.optimizer.pth")
                             if "policy.optimizer.pth" in names else None)
    except (zipfile.BadZipFile, OSError) as exc:
        raise PolicyFileError(f"{where} is a corrupt zip file ({exc})") from None
    try:
        meta = json.loads(raw_meta)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFileError(f"{where}: {META_NAME} is not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyFileError(f"{where}: {META_NAME} is not a gpslab PPO header")
    version = meta.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version > FORMAT_VERSION:
        raise PolicyFileError(f"{where} uses format version {version!r}; this gpslab reads up "
                              f"to {FORMAT_VERSION}")
    if version == 1:
        meta = _from_version_1(meta)
    arrays = _load_tensors(raw_policy, "policy.pth", where)
    if not isinstance(arrays, dict) or OPTIMIZER_KEY in arrays:
        raise PolicyFileError(f"{where}: policy.pth does not hold a dict of the policy's tensors")
    arrays = dict(arrays)
    results = meta.get("results")
    if isinstance(results, dict) and results.get("training") is not None:  # a checkpoint
        if raw_optimizer is None:
            raise PolicyFileError(f"{where} is a checkpoint without policy.optimizer.pth")
        arrays[OPTIMIZER_KEY] = _load_tensors(raw_optimizer, "policy.optimizer.pth", where)
    return arrays, meta
