"""What the algorithms' files share: JSON-safe values, the env a policy file names (re-made
only when that is safe) and the checkpoint of a run folder."""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["checkpoint_path", "jsonable", "plain_value", "remake_saved_env"]


def checkpoint_path(path: str | os.PathLike, file_name: str = "checkpoint.safetensors") -> Path:
    """The checkpoint file of a gps-train run folder (``file_name`` in it), or ``path``
    itself when it is a file."""
    p = Path(path)
    return p / file_name if p.is_dir() else p


def jsonable(value: Any) -> Any:
    """``value`` made JSON-serialisable (tuples/arrays -> lists, non-finite floats -> None)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if np.isfinite(v) else None
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


_PLAIN_STRING = re.compile(r"^[A-Za-z0-9_.+-]{1,64}$")


def plain_value(value: Any) -> bool:
    """JSON values a policy file may pass to an env constructor: numbers, bools, None, short
    identifier-like strings (no path separators) and lists of those."""
    if value is None or isinstance(value, (bool, int, float)):
        return True
    if isinstance(value, str):
        return bool(_PLAIN_STRING.match(value))
    if isinstance(value, list):
        return all(plain_value(v) for v in value)
    return False


def remake_saved_env(env_id: Any, env_kwargs: dict) -> Any:
    """The env a policy file names, re-made only when that is safe; else None (with a warning)."""
    from gpslab.envs import ENV_IDS

    if not isinstance(env_id, str) or env_id not in ENV_IDS:
        warnings.warn(f"the policy file names env {env_id!r}, which is not a gpslab env id; "
                      "it is not re-made (pass env=...)", stacklevel=3)
        return None
    safe = {k: v for k, v in env_kwargs.items() if isinstance(k, str) and plain_value(v)
            and k != "render_mode"}
    dropped = sorted(set(env_kwargs) - set(safe))
    if dropped:
        warnings.warn(f"env kwargs {dropped} from the policy file are not re-applied (only plain "
                      "numbers and names are)", stacklevel=3)
    try:
        import gymnasium

        import gpslab  # noqa: F401

        return gymnasium.make(env_id, **safe)
    except Exception as exc:  # noqa: BLE001 (a bad saved kwarg: load without an env)
        warnings.warn(f"could not re-make env {env_id!r} ({exc}); loaded without an env, "
                      "observations are taken as simulator states", stacklevel=3)
        return None
