"""Settings records: one frozen dataclass per algorithm or planner, defaults defined once.

A settings class (e.g. :class:`gpslab.algos.ilqr.ILQRSettings`) is the single place where an
option's default, type and valid range live. The algorithm's constructor takes the options
as keyword arguments and builds its settings from them; policy files store them as JSON
(:meth:`Settings.to_dict` / :meth:`Settings.from_dict`); Hydra's config group gets the same
defaults through :func:`register` (``configs/algo/ilqr.yaml`` then only chooses and
overrides); the docs point at the dataclass.

Every field is checked in ``__post_init__`` and a wrong value raises ``ValueError`` naming the
key and the value (``horizon must be an integer >= 1, got 'abc'``), so a bad configuration
fails before any work starts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "Settings",
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "register",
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


def register(group: str, node_name: str, settings_cls: type[Settings], **extra: Any) -> None:
    """Register ``settings_cls``'s defaults (plus ``extra`` keys, e.g. ``name: ilqr``) with
    Hydra's ConfigStore as ``group/node_name``, so that a YAML file of that group can start with
    ``defaults: [<node_name>, _self_]`` and only override.

    The node is stored untyped: values are checked by the settings class when the algorithm
    is built (one message naming key and value), not by OmegaConf's type system.
    """
    from hydra.core.config_store import ConfigStore

    node = dict(extra)
    node.update(settings_cls().to_dict())
    ConfigStore.instance().store(group=group, name=node_name, node=node)
