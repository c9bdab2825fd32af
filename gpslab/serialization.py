"""Pickle-free policy and checkpoint files.

One file per saved object: a safetensors file whose tensors are the numeric arrays and whose
header metadata carries a JSON document (class name, hyperparameters, format version). Loading
never executes code from the file. Writes go to a temporary file in the same folder and are
moved into place atomically, so a failed save never destroys an earlier good file.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "PolicyFileError", "atomic_write", "load_arrays", "policy_path",
           "save_arrays", "write_text"]

FORMAT_NAME = "gpslab"
FORMAT_VERSION = 1
DEFAULT_SUFFIX = ".safetensors"


class PolicyFileError(ValueError):
    """A file is missing, corrupt, foreign, or holds a different kind of object than expected."""


def policy_path(path: str | os.PathLike) -> Path:
    """``path`` with the default suffix ``.safetensors`` added when it has none."""
    p = Path(path)
    return p if p.suffix else p.with_suffix(DEFAULT_SUFFIX)


def save_arrays(path: str | os.PathLike, arrays: dict[str, np.ndarray], *, kind: str,
                metadata: dict[str, Any] | None = None) -> Path:
    """Write ``arrays`` and JSON-serialisable ``metadata`` as a gpslab file of type ``kind``.

    Returns the path written (suffix ``.safetensors`` added if ``path`` has none).
    """
    from safetensors.numpy import save

    path = policy_path(path)
    try:
        meta_json = json.dumps(metadata or {}, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"metadata for {kind} is not JSON-serialisable: {exc}") from exc
    clean = {}
    for name, arr in arrays.items():
        a = np.ascontiguousarray(np.asarray(arr))
        if a.dtype == object:
            raise TypeError(f"array {name!r} has dtype object; only numeric arrays can be saved")
        clean[name] = a
    header = {"format": FORMAT_NAME, "format_version": str(FORMAT_VERSION), "kind": kind,
              "metadata": meta_json}
    blob = save(clean, metadata=header)
    with atomic_write(path) as tmp:
        tmp.write_bytes(blob)
    return path


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, suffix: str = ".tmp"):
    """Yield a temporary path in ``path``'s folder to write; on success it is fsynced and
    renamed over ``path`` (atomic on POSIX), on any error (or interrupt) removed, so a failed or
    killed write never leaves a half-written file where a good one was. Temporary files of
    ``path`` left by a killed process (SIGKILL runs no cleanup) are removed first: one writer
    per file, as gpslab's runs are."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # a SIGKILL during an earlier write of this file leaves its temporary file: remove it
    for stale in path.parent.glob(glob.escape(path.name) + ".*" + glob.escape(suffix)):
        stale.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> Path:
    """``text`` into ``path`` through :func:`atomic_write` (a summary, a config); returns it."""
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return path


def load_arrays(path: str | os.PathLike, *, kind: str | None = None
                ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a gpslab file; return ``(arrays, metadata)``.

    Raises :class:`PolicyFileError` (a ``ValueError``) naming the file when it does not exist,
    is not a safetensors file, was not written by gpslab, has a newer format version, or holds
    another ``kind`` of object than the one asked for.
    """
    from safetensors import safe_open

    p = Path(path)
    if not p.exists() and not p.suffix and policy_path(p).exists():
        p = policy_path(p)
    if not p.is_file():
        raise PolicyFileError(f"policy file {str(p)!r} does not exist")
    try:
        with safe_open(str(p), framework="numpy") as fh:
            header = fh.metadata() or {}
            arrays = {k: fh.get_tensor(k) for k in fh.keys()}
    except Exception as exc:  # safetensors raises its own error types for corrupt headers
        raise PolicyFileError(f"{str(p)!r} is not a readable gpslab policy file "
                              f"(not valid safetensors: {exc})") from exc
    if header.get("format") != FORMAT_NAME:
        raise PolicyFileError(f"{str(p)!r} is a safetensors file but not a gpslab policy file "
                              "(no gpslab header)")
    try:
        version = int(header.get("format_version", "0"))
    except ValueError as exc:
        raise PolicyFileError(f"{str(p)!r} has an unreadable format version") from exc
    if version > FORMAT_VERSION:
        raise PolicyFileError(f"{str(p)!r} uses format version {version}; this gpslab reads "
                              f"up to {FORMAT_VERSION}")
    if kind is not None and header.get("kind") != kind:
        raise PolicyFileError(f"{str(p)!r} holds a {header.get('kind')!r}, not a {kind!r}")
    try:
        metadata = json.loads(header.get("metadata", "{}"))
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{str(p)!r} has corrupt metadata: {exc}") from exc
    return arrays, metadata
