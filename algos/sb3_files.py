"""The file format of gpslab's stable-baselines3 baselines (:class:`gpslab.algos.PPO`,
:class:`gpslab.algos.SAC`): SB3's own zip plus one JSON member, ``gpslab.json``, read without
unpickling anything.

``write_zip`` lets SB3 write its zip (``data``, ``policy.pth``, the optimizers' ``.pth``
members, ``pytorch_variables.pth``, so that ``stable_baselines3.PPO.load(path)`` /
``SAC.load`` work for users who trust the file) and appends ``gpslab.json``: the metadata
:meth:`BaseAlgorithm.save` builds for every algorithm (class, hyperparameters, env id and
kwargs, seed, env steps, results and, in a checkpoint, ``results.training``) plus the format
name (``gpslab-ppo``, ``gpslab-sac``) and version and the observation and action spaces, and,
for a SAC checkpoint, ``replay_buffer.npz`` (plain arrays). ``read_zip`` never reads ``data``
(SB3's loader unpickles it: a crafted zip runs code there); it reads ``gpslab.json``, the
``.pth`` members with ``torch.load(weights_only=True)`` (tensors and plain containers only) and
``.npz`` members with ``numpy.load(allow_pickle=False)``. The policy is then rebuilt from the
metadata by the algorithm and every tensor's name, dtype and shape is checked against it
(:func:`check_state_dict`); a checkpoint's optimizer states are checked against the
parameters they update (:func:`check_optimizer_state`).

Format versions: 2 (this one) stores the shared metadata layout; version-1 PPO files
(``settings`` and ``train`` keys, gpslab before the common algorithm base) load as policies.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.serialization import PolicyFileError, atomic_write

__all__ = ["FORMAT_VERSION", "META_NAME", "OPTIMIZER_KEY", "check_optimizer_state",
           "check_spaces", "check_state_dict", "read_zip", "space_from_meta", "space_meta",
           "write_zip"]

#: the member of the zip that gpslab reads (JSON), and the format version (the format name,
#: ``gpslab-<algorithm>``, is the algorithm's)
META_NAME = "gpslab.json"
FORMAT_VERSION = 2
#: the key of a PPO checkpoint's optimizer state among the arrays :func:`read_zip` returns
OPTIMIZER_KEY = "train.optimizer"


# -- spaces and the policy the metadata describes ----------------------------------------------
def space_meta(space) -> dict[str, Any]:
    """A Box space as JSON: shape, dtype, bounds (``None`` for an unbounded coordinate)."""
    import gymnasium

    if not isinstance(space, gymnasium.spaces.Box):
        raise TypeError(f"gpslab's SB3 baselines support Box spaces, got "
                        f"{type(space).__name__}")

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


def check_spaces(env, obs_space, act_space) -> None:
    """``ValueError`` unless ``env``'s observation and action spaces have the saved shapes."""
    for name, saved, given in (("observation", obs_space, env.observation_space),
                               ("action", act_space, env.action_space)):
        if getattr(given, "shape", None) != saved.shape:
            raise ValueError(f"the policy's {name} space has shape {saved.shape}, the env's "
                             f"{getattr(given, 'shape', None)}")


def check_state_dict(state: Any, expected: dict, member: str = "policy.pth") -> None:
    """``ValueError`` naming the first tensor whose name, dtype or shape is not the one of
    ``expected`` (the rebuilt policy's ``state_dict()``), or that holds NaN/inf; ``member``
    names the zip member in messages."""
    import torch

    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{member} does not hold a dict of tensors")
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ValueError(f"{member} tensors do not fit the saved architecture (missing "
                         f"{missing}, unexpected {extra})")
    for name, want in expected.items():
        got = state[name]
        if got.dtype != want.dtype or tuple(got.shape) != tuple(want.shape):
            raise ValueError(f"tensor {name!r} is {got.dtype} {tuple(got.shape)}, expected "
                             f"{want.dtype} {tuple(want.shape)}")
        if not bool(torch.isfinite(got).all()):
            raise ValueError(f"tensor {name!r} holds NaN or inf")


def check_optimizer_state(state: Any, params: list,
                          member: str = "policy.optimizer.pth") -> None:
    """``ValueError`` unless ``state`` is an optimizer ``state_dict()`` over exactly ``params``
    (the parameters it updates, in order) whose per-parameter tensors (Adam's moments) have the
    parameters' shapes and are finite; ``member`` names the zip member in messages."""
    import torch

    if not isinstance(state, dict) or set(state) != {"state", "param_groups"}:
        raise ValueError(f"{member} is not an optimizer state")
    groups = state["param_groups"]
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        raise ValueError(f"{member}: param_groups is not a list of dicts")
    ids = [i for g in groups for i in g.get("params", [])]
    if sorted(ids) != list(range(len(params))):
        raise ValueError(f"{member} covers parameters {sorted(ids)}, the model has "
                         f"{len(params)}")
    per_param = state["state"]
    if not isinstance(per_param, dict):
        raise ValueError(f"{member}: state is not a dict")
    for i, entry in per_param.items():
        if i not in range(len(params)) or not isinstance(entry, dict):
            raise ValueError(f"{member}: state of unknown parameter {i!r}")
        for key, value in entry.items():
            if not isinstance(value, torch.Tensor):
                continue
            if value.dim() > 0 and tuple(value.shape) != tuple(params[i].shape):
                raise ValueError(f"{member}: {key} of parameter {i} has shape "
                                 f"{tuple(value.shape)}, the parameter "
                                 f"{tuple(params[i].shape)}")
            if not bool(torch.isfinite(value).all()):
                raise ValueError(f"{member}: {key} of parameter {i} holds NaN or inf")


# -- the zip ----------------------------------------------------------------------------------
def write_zip(path: str | os.PathLike, sb3_model, meta: dict[str, Any], *, fmt: str,
              arrays: dict[str, dict[str, np.ndarray]] | None = None) -> Path:
    """SB3's zip of ``sb3_model`` plus ``gpslab.json`` (``meta`` with the format ``fmt`` and
    the policy's spaces) and, for each ``arrays`` entry, an ``.npz`` member of plain arrays
    (e.g. a SAC checkpoint's ``replay_buffer.npz``), atomically: a temporary file in the same
    folder, fsynced, then renamed over ``path``. Returns the path (suffix ``.zip``)."""
    policy = sb3_model.policy
    meta = {"format": fmt, "format_version": FORMAT_VERSION, **meta,
            "observation_space": space_meta(policy.observation_space),
            "action_space": space_meta(policy.action_space)}
    path = Path(path)
    path = path.with_suffix(".zip") if path.suffix != ".zip" else path
    with atomic_write(path, suffix=".tmp.zip") as tmp:
        sb3_model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as zf:
            zf.writestr(META_NAME, json.dumps(meta, indent=1, allow_nan=False))
            for member, content in (arrays or {}).items():
                with zf.open(member, "w", force_zip64=True) as fh:
                    np.savez(fh, **content)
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


def _load_npz(raw: bytes, member: str, where: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` member, ``allow_pickle=False`` (object arrays are refused)."""
    try:
        data = np.load(io.BytesIO(raw), allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive of named arrays")
        with data:
            return {k: data[k] for k in data.files}
    except (ValueError, OSError, TypeError, zipfile.BadZipFile, EOFError) as exc:
        raise PolicyFileError(f"{where}: {member} is not a plain array file, refused "
                              f"({type(exc).__name__}: {exc})") from None


def _from_version_1(meta: dict[str, Any]) -> dict[str, Any]:
    """A version-1 header in the layout of version 2 (its ``train`` record is not a
    checkpoint of this version: such a file loads as a policy)."""
    out = {k: v for k, v in meta.items() if k not in ("settings", "train")}
    out["hyperparameters"] = meta.get("settings") or {}
    return out


def read_zip(path: str | os.PathLike, *, fmt: str, label: str, train_members: dict[str, str],
             optional: tuple[str, ...] = ()) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(arrays, meta)`` of a zip :func:`write_zip` wrote with format ``fmt``: the tensors of
    ``policy.pth`` by name, for a checkpoint also each of ``train_members`` (zip member ->
    the key it gets among the arrays: the optimizers' states, ``.npz`` members as dicts of
    arrays; those in ``optional`` only where present, e.g. SAC's entropy optimizer), and the
    ``gpslab.json`` header; SB3's pickled ``data`` member is never read. ``label`` names the
    algorithm in messages (``"PPO"``).

    Raises :class:`gpslab.serialization.PolicyFileError` (a ``ValueError``) for a missing file,
    one that is not a zip, a zip without ``gpslab.json`` (SB3's own zips), one of another
    algorithm, malformed or newer metadata, or members that are not plain tensor/array files.
    """
    p, where = Path(path), repr(str(path))
    if not p.is_file():
        raise PolicyFileError(f"policy file {where} does not exist")
    if not zipfile.is_zipfile(p):
        raise PolicyFileError(f"{where} is not a zip file: {label} policies are the zips "
                              f"gpslab's {label}.save writes")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            if META_NAME not in names:
                raise PolicyFileError(
                    f"{where} has no {META_NAME}: not written by gpslab's {label}. gpslab does "
                    "not read SB3's 'data' member (it is unpickled by SB3's loader and can run "
                    f"code); load it with stable_baselines3.{label}.load only if you trust its "
                    "source")
            if "policy.pth" not in names:
                raise PolicyFileError(f"{where} has no policy.pth")
            raw_meta, raw_policy = zf.read(META_NAME), zf.read("policy.pth")
            raw_train = {m: zf.read(m) for m in train_members if m in names}
    except (zipfile.BadZipFile, OSError) as exc:
        raise PolicyFileError(f"{where} is a corrupt zip file ({exc})") from None
    try:
        meta = json.loads(raw_meta)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFileError(f"{where}: {META_NAME} is not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or not str(meta.get("format", "")).startswith("gpslab-"):
        raise PolicyFileError(f"{where}: {META_NAME} is not a gpslab {label} header")
    if meta.get("format") != fmt:
        raise PolicyFileError(f"{where} is a {meta.get('format')!r} file, not {fmt!r}: load it "
                              f"with the algorithm that wrote it (its class: "
                              f"{meta.get('class')!r})")
    version = meta.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or not \
            1 <= version <= FORMAT_VERSION:
        raise PolicyFileError(f"{where} uses format version {version!r}; this gpslab reads up "
                              f"to {FORMAT_VERSION}")
    if version == 1:
        meta = _from_version_1(meta)
    arrays = _load_tensors(raw_policy, "policy.pth", where)
    if not isinstance(arrays, dict) or not all(isinstance(k, str) and not k.startswith("train.")
                                               for k in arrays):
        raise PolicyFileError(f"{where}: policy.pth does not hold a dict of the policy's tensors")
    arrays = dict(arrays)
    results = meta.get("results")
    if isinstance(results, dict) and results.get("training") is not None:  # a checkpoint
        for member, key in train_members.items():
            if member not in raw_train:
                if member in optional:
                    continue
                raise PolicyFileError(f"{where} is a checkpoint without {member}")
            load = _load_npz if member.endswith(".npz") else _load_tensors
            arrays[key] = load(raw_train[member], member, where)
    return arrays, meta
