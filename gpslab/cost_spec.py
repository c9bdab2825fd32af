"""The terms of a :class:`gpslab.cost_terms.TermCost` read from their config and checked
against a MuJoCo model: :class:`TermResolver` turns each mapping (``term``, the element key,
``norm``, ``param``, ``target``, ``weight``, ``terminal_weight``, ``axes``, ``index``, ``name``)
into a :class:`Term` that says what to read (state or control columns, a site or body id, axes,
sensordata entries) and how to weigh it. Every error names the term ("cost term <i>
(<name or kind>)", i from 0) and, for a misspelled name, lists the model's names of that kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

__all__ = ["KINDS", "NORMS", "Term", "TermResolver"]

#: term kind -> the key naming its element (joint, site, ...)
KINDS = {"qpos": "joint", "qvel": "joint", "site_pos": "site", "body_vel": "body",
         "sensor": "sensor", "ctrl": "actuator"}
NORMS = ("quadratic", "smooth_abs", "cosine", "linear")
_COMMON = ("term", "name", "norm", "param", "target", "weight", "terminal_weight")
_EXTRA = {"qpos": ("joint",), "qvel": ("joint",), "site_pos": ("site", "axes"),
          "body_vel": ("body", "axes"), "sensor": ("sensor", "index"), "ctrl": ("actuator",)}
#: element key -> (MuJoCo object type, the model's count of them, plural)
_ELEMENT = {k: (getattr(mujoco.mjtObj, f"mjOBJ_{k.upper()}"), count, plural) for k, count, plural in
            [("joint", "njnt", "joints"), ("site", "nsite", "sites"), ("body", "nbody", "bodies"),
             ("sensor", "nsensor", "sensors"), ("actuator", "nu", "actuators")]}
_FREE, _BALL = mujoco.mjtJoint.mjJNT_FREE.value, mujoco.mjtJoint.mjJNT_BALL.value
_HINGE = mujoco.mjtJoint.mjJNT_HINGE.value
_NQ, _NV = {_FREE: 7, _BALL: 4}, {_FREE: 6, _BALL: 3}  # qpos / qvel entries (hinge, slide: 1)


def _plain(v: Any) -> Any:
    """A config value as plain Python (OmegaConf's DictConfig / ListConfig included)."""
    if hasattr(v, "items"):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
        return v
    return [_plain(x) for x in v]


def _names(model, kind: str) -> list[str]:
    """The names the model gives to its objects of one kind (unnamed ones left out)."""
    obj, count, _ = _ELEMENT[kind]
    return [n for i in range(getattr(model, count)) if (n := mujoco.mj_id2name(model, obj, i))]


@dataclass
class Term:
    """One resolved term: what to read, how to weigh it (see the module docstring)."""

    index: int                      # its place in the list, from 0
    label: str
    kind: str
    norm: str
    param: float                    # smooth_abs's p
    weight: float
    terminal_weight: float
    target: np.ndarray              # (k,)
    cols: np.ndarray | None = None  # columns of z = (x, u): qpos, qvel, ctrl terms
    wrap: np.ndarray | None = None  # (k,) bool: wrapped components (unlimited hinges)
    obj: int = -1                   # site or body id
    axes: np.ndarray | None = None  # components of a position or velocity
    sens: np.ndarray | None = None  # sensordata entries
    quat_joints: tuple = ()         # free/ball joints whose qpos the residual depends on


class TermResolver:
    """Reads and checks cost terms against ``model`` (``kin``: its
    :class:`gpslab.kinematics.Kinematics`, for the joints a point depends on); ``state_dim``
    and ``action_dim`` place the control columns after the state's."""

    def __init__(self, model: mujoco.MjModel, kin, state_dim: int, action_dim: int):
        self.model, self.kin = model, kin
        self.nq, self.state_dim, self.action_dim = int(model.nq), int(state_dim), int(action_dim)

    def resolve(self, terms) -> list[Term]:
        """The terms (a list of mappings: dicts or OmegaConf nodes), each checked."""
        return [self._resolve(i, spec) for i, spec in enumerate(self._specs(terms))]

    @staticmethod
    def _specs(terms) -> list[dict]:
        if isinstance(terms, (str, bytes)) or hasattr(terms, "items") or not hasattr(terms, "__iter__"):
            raise TypeError(f"cost terms must be a list of mappings, got {type(terms).__name__}")
        specs = [_plain(v) for v in terms]
        for i, s in enumerate(specs):
            if not isinstance(s, dict):
                raise ValueError(f"cost term {i}: expected a mapping, got {type(s).__name__}")
        return specs

    def _resolve(self, i: int, spec: dict) -> Term:
        kind = spec.get("term")
        where = f"cost term {i} ({spec.get('name') or kind})"
        if kind not in KINDS:
            raise ValueError(f"{where}: unknown term kind {kind!r}; kinds: {list(KINDS)}")
        if "name" in spec and (not isinstance(spec["name"], str) or not spec["name"]):
            raise ValueError(f"{where}: name must be a non-empty string, got {spec['name']!r}")
        unknown = [k for k in spec if k not in _COMMON + _EXTRA[kind]]
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; a {kind} term takes "
                             f"{list(_COMMON + _EXTRA[kind])}")
        norm = spec.get("norm", "quadratic")
        if norm not in NORMS:
            raise ValueError(f"{where}: unknown norm {norm!r}; norms: {list(NORMS)}")
        param = 0.1
        if "param" in spec:
            if norm != "smooth_abs":
                raise ValueError(f"{where}: 'param' applies to the smooth_abs norm only, not {norm}")
            param = self._number(where, "param", spec["param"])
            if param <= 0:
                raise ValueError(f"{where}: param must be > 0, got {param!r}")
        w = self._number(where, "weight", spec.get("weight", 1.0))
        wN = self._number(where, "terminal_weight", spec.get("terminal_weight", 0.0))
        for key, val in (("weight", w), ("terminal_weight", wN)):
            if val < 0 and norm != "linear":
                raise ValueError(f"{where}: {key} {val!r} < 0 on the {norm} norm (unbounded "
                                 "below or rewarding error); only linear terms take negative weights")
        if kind == "ctrl" and wN != 0:
            raise ValueError(f"{where}: a ctrl term has no terminal_weight (there is no control "
                             f"at the final state), got {wN!r}")
        key = KINDS[kind]
        t = Term(i, "", kind, norm, param, w, wN, np.zeros(0))
        names = getattr(self, f"_resolve_{kind}")(t, where, key, spec)
        t.label = spec.get("name") or (f"{kind}:{','.join(names)}" if names else kind)
        k = len(t.cols) if t.cols is not None else len(t.axes) if t.axes is not None else len(t.sens)
        t.target = self._target(where, spec.get("target", 0.0), k)
        if t.wrap is not None:  # a wrapped difference only where the norm is not periodic itself
            t.wrap = t.wrap if norm in ("quadratic", "smooth_abs") and t.wrap.any() else None
        return t

    @staticmethod
    def _number(where: str, key: str, v) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v):
            raise ValueError(f"{where}: {key} must be a finite number, got {v!r}")
        return float(v)

    @staticmethod
    def _target(where: str, v, k: int) -> np.ndarray:
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: target must be a number or a list of numbers, got {v!r}") \
                from None
        if arr.ndim > 1 or (arr.ndim == 1 and arr.size != k):
            raise ValueError(f"{where}: target has {arr.size} entries, the residual has {k}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}: target must be finite, got {v!r}")
        return np.broadcast_to(arr, (k,)).copy()

    def _ids(self, where: str, key: str, value, *, many: bool) -> tuple[list[int], list[str]]:
        vals = value if isinstance(value, list) else [value]
        if not vals or (not many and len(vals) != 1):
            raise ValueError(f"{where}: '{key}' must name {'one or more' if many else 'one'} "
                             f"{key}(s), got {value!r}")
        ids = []
        for name in vals:
            if not isinstance(name, str):
                raise ValueError(f"{where}: '{key}' must be a name (a string), got {name!r}")
            j = mujoco.mj_name2id(self.model, _ELEMENT[key][0], name)
            if j < 0:
                raise ValueError(f"{where}: no {key} {name!r} in the model; its {_ELEMENT[key][2]}: "
                                 f"{_names(self.model, key)}")
            ids.append(j)
        if len(set(ids)) < len(ids):
            raise ValueError(f"{where}: '{key}' names a {key} twice: {vals}")
        return ids, vals

    def _quat_joints(self, joint_ids) -> tuple:
        return tuple(mujoco.mj_id2name(self.model, _ELEMENT["joint"][0], j) or f"#{j}"
                     for j in joint_ids if self.model.jnt_type[j] in (_FREE, _BALL))

    def _resolve_qpos(self, t, where, key, spec):
        ids, names = self._ids(where, key, spec.get(key), many=True)
        m = self.model
        cols, wrap = [], []
        for j in ids:
            a, nq = int(m.jnt_qposadr[j]), _NQ.get(int(m.jnt_type[j]), 1)
            cols += range(a, a + nq)
            wrap += [m.jnt_type[j] == _HINGE and not m.jnt_limited[j]] * nq
        t.cols, t.wrap, t.quat_joints = np.array(cols), np.array(wrap, dtype=bool), self._quat_joints(ids)
        return names

    def _resolve_qvel(self, t, where, key, spec):
        ids, names = self._ids(where, key, spec.get(key), many=True)
        adr, typ = self.model.jnt_dofadr, self.model.jnt_type
        t.cols = self.nq + np.array([d for j in ids for d in range(adr[j], adr[j] + _NV.get(int(typ[j]), 1))])
        return names

    def _axes(self, where, spec_axes) -> np.ndarray:
        axes = "xyz" if spec_axes is None else spec_axes
        if not isinstance(axes, str) or not axes or set(axes) - set("xyz") or len(set(axes)) < len(axes):
            raise ValueError(f"{where}: axes must be a non-empty string of distinct letters from "
                             f"'xyz', got {spec_axes!r}")
        return np.array(["xyz".index(a) for a in axes])

    def _resolve_site_pos(self, t, where, key, spec):  # site_pos and body_vel: a point's
        (t.obj,), names = self._ids(where, key, spec.get(key), many=False)
        t.axes = self._axes(where, spec.get("axes"))
        body = int(self.model.site_bodyid[t.obj]) if key == "site" else t.obj
        t.quat_joints = self._quat_joints(self.kin.chain_joints(body))
        return names

    _resolve_body_vel = _resolve_site_pos

    def _resolve_sensor(self, t, where, key, spec):
        (s,), names = self._ids(where, key, spec.get(key), many=False)
        m, t.obj = self.model, s
        dim, adr = int(m.sensor_dim[s]), int(m.sensor_adr[s])
        index = spec.get("index")
        idx = list(range(dim)) if index is None else (index if isinstance(index, list) else [index])
        if not idx or any(isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < dim
                          for k in idx) or len(set(idx)) < len(idx):
            raise ValueError(f"{where}: index must list distinct components of sensor "
                             f"{names[0]!r} in [0, {dim}), got {index!r}")
        t.sens = adr + np.array(idx)
        t.quat_joints = self._quat_joints(range(m.njnt))  # a sensor may read any of the state
        return names

    def _resolve_ctrl(self, t, where, key, spec):
        if spec.get(key) is not None:
            ids, names = self._ids(where, key, spec[key], many=True)
        elif self.action_dim == 0:
            raise ValueError(f"{where}: the model has no actuators")
        else:
            ids, names = list(range(self.action_dim)), []
        t.cols = self.state_dim + np.array(ids)
        return names
