"""Argument checks used at every public boundary.

Each check raises ``ValueError`` (or ``TypeError``) naming the offending argument and what is
wrong with it, so bad input fails before any work starts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "as_array",
    "check_horizon",
    "check_positive",
    "check_pd",
    "check_psd",
    "check_shape",
    "wrap_angle",
]


def as_array(name: str, value, *, ndim: int | None = None, shape: Sequence[int | None] | None = None,
             finite: bool = True, dtype=np.float64) -> np.ndarray:
    """Convert ``value`` to an array, checking dimensionality, shape and finiteness.

    ``shape`` may contain ``None`` for free dimensions. Raises ``ValueError`` naming ``name``.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be array-like of numbers, got {type(value).__name__}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None:
        check_shape(name, arr, shape)
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries (NaN or inf)")
    return arr


def check_shape(name: str, arr: np.ndarray, shape: Sequence[int | None]) -> None:
    """Raise ``ValueError`` unless ``arr.shape`` matches ``shape`` (``None`` matches anything)."""
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")


def check_psd(name: str, M: np.ndarray, *, tol: float = 1e-9) -> np.ndarray:
    """Check that ``M`` (..., n, n) is symmetric positive semi-definite; return it as float array."""
    M = as_array(name, M)
    if M.ndim < 2 or M.shape[-1] != M.shape[-2]:
        raise ValueError(f"{name} must be a square matrix, got shape {M.shape}")
    scale = max(1.0, float(np.max(np.abs(M), initial=0.0)))
    if not np.allclose(M, np.swapaxes(M, -1, -2), atol=tol * scale, rtol=0.0):
        raise ValueError(f"{name} must be symmetric")
    eig = np.linalg.eigvalsh(M)
    if np.min(eig, initial=np.inf) < -tol * scale:
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue {eig.min():.3g})")
    return M


def check_pd(name: str, M: np.ndarray, *, tol: float = 1e-12) -> np.ndarray:
    """Check that ``M`` (..., n, n) is symmetric positive definite; return it as float array."""
    M = check_psd(name, M)
    eig = np.linalg.eigvalsh(M)
    if np.min(eig, initial=np.inf) <= tol * max(1.0, float(np.max(np.abs(M), initial=0.0))):
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {eig.min():.3g})")
    return M


def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Return ``float(value)``; raise ``ValueError`` unless it is finite and > 0 (>= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def check_horizon(name: str, value) -> int:
    """Return ``int(value)``; raise ``ValueError`` unless it is an integer >= 1."""
    if isinstance(value, bool) or not float(value).is_integer() or int(value) < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def wrap_angle(theta):
    """Wrap angles (radians, a float or an array) to [-pi, pi).

    Plain arithmetic, no ``np.asarray``: numba compiles it to scalar operations inside the
    pendulum's compiled kernels (an array conversion there allocates per call and was measured
    to halve the compiled rollouts' speed).
    """
    return (theta + np.pi) % (2.0 * np.pi) - np.pi
