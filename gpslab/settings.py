"""Settings records: one frozen dataclass per algorithm or planner, defaults defined once.

A settings class (e.g. :class:`gpslab.algos.ilqr.ILQRSettings`) is the single place where an
option's default, type and valid range live. The algorithm's constructor takes the options
as keyword arguments and builds its settings from them; policy files store them as JSON
(:meth:`Settings.to_dict` / :meth:`Settings.from_dict`); Hydra's config group gets the same
defaults through :func:`register` (``configs/algo/ilqr.yaml`` then only chooses and
overrides); the docs point at the dataclass.

Fields carry real types (``int``, ``float``, ``bool``, ``str``, ``Literal`` choices, tuples,
``int | None``). :func:`register` turns them into a typed structured-config node, so Hydra
refuses a value of the wrong type while it composes, naming the key (``algo.max_iter=abc``:
``Value 'abc' of type 'str' could not be converted to Integer ... full_key: algo.max_iter``).

Every field is checked in ``__post_init__`` and a wrong value raises ``ValueError`` naming the
key and the value (``horizon must be an integer >= 1, got 'abc'``), so a bad configuration
fails before any work starts.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import operator
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "Settings",
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "register",
    "schema",
    "schema_type",
]

S = TypeVar("S", bound="Settings")


def check_int(name: str, value: Any, low: int | None = 1, *, optional: bool = False) -> int | None:
    """``int(value)``; ``ValueError`` naming ``name`` unless it is an integer >= ``low``.

    Integral floats (``137.0``) are accepted; strings, bools and fractions are not.
    """
    if value is None and optional:
        return None
    ok = False
    if not isinstance(value, (bool, str)) and value is not None:
        try:
            v = float(value)
            ok = math.isfinite(v) and v.is_integer()
        except (TypeError, ValueError):
            ok = False
    if not ok or (low is not None and int(value) < low):
        bound = f" >= {low}" if low is not None else ""
        raise ValueError(f"{name} must be an integer{bound}, got {value!r}")
    return int(value)


def check_float(name: str, value: Any, *, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False, optional: bool = False
                ) -> float | None:
    """``float(value)``; ``ValueError`` naming ``name`` unless it is a finite number in range."""
    if value is None and optional:
        return None
    if isinstance(value, (bool, str)) or value is None:
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    bad = not math.isfinite(v)
    if low is not None:
        bad |= v <= low if low_open else v < low
    if high is not None:
        bad |= v >= high if high_open else v > high
    if bad:
        lo = "" if low is None else f"{'(' if low_open else '['}{low}"
        hi = "" if high is None else f"{high}{')' if high_open else ']'}"
        where = f" in {lo or '(-inf'}, {hi or 'inf)'}" if (low is not None or high is not None) else ""
        raise ValueError(f"{name} must be a finite number{where}, got {value!r}")
    return v


def check_bool(name: str, value: Any) -> bool:
    """``value`` if it is a bool (numpy bools too); ``ValueError`` naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be true or false, got {value!r}")


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> Any:
    """``value`` if it is one of ``choices``; ``ValueError`` listing them otherwise."""
    if isinstance(value, np.bool_):
        value = bool(value)
    if isinstance(value, bool) and not any(isinstance(c, bool) for c in choices):
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    for c in choices:
        if value == c and isinstance(value, bool) == isinstance(c, bool):
            return c
    raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")


def _plain(value: Any) -> Any:
    """JSON-able form of a field value (tuples and arrays -> lists)."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    return value


@dataclasses.dataclass(frozen=True)
class Settings:
    """Base of gpslab's settings records (see the module docstring).

    Subclasses are frozen dataclasses whose ``__post_init__`` validates (and may normalise,
    through ``object.__setattr__``) every field, calling ``super().__post_init__()``.
    """

    def __post_init__(self) -> None:
        pass

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The option names, in declaration order."""
        names = cls.__dict__.get("_field_names")
        if names is None:
            names = tuple(f.name for f in dataclasses.fields(cls))
            cls._field_names = names  # per class: subclasses compute their own
        return names

    def to_dict(self) -> dict[str, Any]:
        """The options as a JSON-serialisable dict (tuples as lists)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls: type[S], values: dict[str, Any] | None = None, *, where: str = "",
                  **overrides: Any) -> S:
        """Build from a dict (e.g. a policy file's JSON or a Hydra node) plus ``overrides``.

        Unknown keys raise ``ValueError`` naming them and listing the valid ones; ``where``
        (e.g. ``"algo."``) prefixes the key names in messages.
        """
        merged = dict(values or {})
        merged.update(overrides)
        names = cls.field_names()
        unknown = sorted(k for k in merged if k not in names)
        if unknown:
            raise ValueError(f"unknown key(s) {[where + k for k in unknown]} for "
                             f"{cls.__name__}; valid keys: {sorted(names)}")
        try:
            return cls(**merged)
        except ValueError as exc:
            if where:
                raise ValueError(f"{where}{exc}") from None
            raise

    def replace(self: S, **changes: Any) -> S:
        """A copy with some options changed (validated again)."""
        return type(self).from_dict(self.to_dict(), **changes)


#: primitive types OmegaConf nodes hold, each with its own conversion and check
_PRIMITIVES = (int, float, bool, str)


def schema_type(tp: Any) -> Any:
    """The OmegaConf 2.3 structured-config type of a settings field annotated ``tp``.

    OmegaConf knows primitives, ``T | None``, unions of primitives, ``list[T]`` and ``dict`` but
    not ``Literal`` or tuples, so: a ``Literal`` becomes the type of its choices (``str``; a
    union such as ``str | bool`` when they mix), ``tuple[T, ...]`` a ``list[T]``, a tuple of
    mixed element types a ``list[Any]``, a container inside a container ``Any`` (nested typed
    lists refuse ``1`` for a float), and a union holding a container ``Any``. The choices,
    ranges and lengths are then checked by the settings class's ``__post_init__``.
    """
    return _schema_type(tp, top=True)


def _schema_type(tp: Any, *, top: bool) -> Any:
    if tp is Any or tp in _PRIMITIVES:
        return tp
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        kinds = list(dict.fromkeys(type(a) for a in args))
        if not all(k in _PRIMITIVES for k in kinds):
            return Any
        return functools.reduce(operator.or_, kinds)
    if origin in (typing.Union, types.UnionType):
        optional = type(None) in args
        parts = [_schema_type(a, top=top) for a in args if a is not type(None)]
        flat = list(dict.fromkeys(
            p for part in parts
            for p in (typing.get_args(part)
                      if typing.get_origin(part) in (typing.Union, types.UnionType) else (part,))))
        if len(flat) == 1:
            inner = flat[0]
        elif all(p in _PRIMITIVES for p in flat):
            inner = functools.reduce(operator.or_, flat)
        else:
            inner = Any
        return inner | None if optional and inner is not Any else inner
    if not top:
        return Any
    if origin in (tuple, list):
        elems = [a for a in args if a is not Ellipsis]
        kinds = list(dict.fromkeys(elems))
        elem = _schema_type(kinds[0], top=False) if len(kinds) == 1 else Any
        return list[elem]
    if origin is dict:
        return dict[str, _schema_type(args[1], top=False) if args else Any]
    if dataclasses.is_dataclass(tp):
        return tp
    return Any


def schema(settings_cls: type[Settings], *, class_name: str | None = None,
           exclude: Sequence[str] = (), nested: Mapping[str, type] | None = None,
           extra: Mapping[str, Any] | None = None) -> type:
    """A structured-config dataclass of ``settings_cls``: one field per option, its type from
    :func:`schema_type` and its default from ``settings_cls()``, less the ``exclude`` fields,
    after the ``extra`` keys (typed from their values, e.g. ``{"name": "ilqr"}``). ``nested``
    gives a field the schema of a sub-node (MPC's ``ilqr``: the inner iLQR's options).
    """
    hints = typing.get_type_hints(settings_cls)
    defaults = settings_cls().to_dict()
    nested = dict(nested or {})
    fields: list[tuple[str, Any, Any]] = []
    for key, value in (extra or {}).items():
        fields.append((key, type(value) if type(value) in _PRIMITIVES else Any,
                       dataclasses.field(default=value)))
    for f in dataclasses.fields(settings_cls):
        if f.name in exclude:
            continue
        tp = nested.get(f.name) or schema_type(hints[f.name])
        value = defaults[f.name]
        if f.name in nested:
            sub = nested[f.name]
            known = {g.name for g in dataclasses.fields(sub)}
            value = {k: v for k, v in (value or {}).items() if k in known}
            default = dataclasses.field(default_factory=lambda sub=sub, v=value: sub(**v))
        elif isinstance(value, (list, dict)):
            default = dataclasses.field(default_factory=lambda v=value: copy.deepcopy(v))
        else:
            default = dataclasses.field(default=value)
        fields.append((f.name, tp, default))
    return dataclasses.make_dataclass(class_name or f"{settings_cls.__name__}Node", fields)


def register(group: str, node_name: str, settings_cls: type[Settings], *,
             nested: Mapping[str, type] | None = None, **extra: Any) -> None:
    """Register ``settings_cls``'s typed defaults (plus ``extra`` keys, e.g. ``name: ilqr``) with
    Hydra's ConfigStore as ``group/node_name``, so that a YAML file of that group can start with
    ``defaults: [<node_name>, _self_]`` and only override.

    The node is the structured config :func:`schema` builds, so OmegaConf refuses a value of the
    wrong type (``algo.max_iter=abc``) when Hydra composes, naming the key; ranges, choices and
    lengths are checked by the settings class when the algorithm is built. The node is left
    open to keys it does not declare: an experiment may set another algorithm's options
    (``experiment=superball algo=ppo`` keeps MDGPS's), which
    :func:`gpslab.algos.config.drop_foreign_keys` drops, and any other unknown key is refused,
    named, by :meth:`Settings.from_dict`.
    """
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    node = OmegaConf.structured(schema(settings_cls, nested=nested, extra=extra))
    OmegaConf.set_struct(node, False)
    ConfigStore.instance().store(group=group, name=node_name, node=node)
