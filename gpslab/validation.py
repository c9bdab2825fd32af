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
    "SYM_RTOL",
    "check_pd",
    "check_psd",
    "check_shape",
    "check_symmetric",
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


SYM_RTOL = 1e-9
"""Largest asymmetry ``max |M - M^T|`` accepted as round-off, relative to ``max |M|``.

Matrices within it are symmetrised (``(M + M^T) / 2``), so solvers that insist on exact symmetry
(scipy's Riccati solvers) never see round-off asymmetry; beyond it they are refused. 1e-9 keeps
the inverse of an SPD matrix with condition number 1e8 (measured asymmetry ~7e-10) acceptable
while a wrongly transposed or triangular matrix (asymmetry ~1) is not.
"""


def _worst(bad: np.ndarray, score: np.ndarray) -> tuple[tuple[int, ...], str]:
    """Index of the worst offending matrix of a stack (by ``score``) and `` at index (...)``
    to put in a message ('' for a single matrix)."""
    if bad.ndim == 0:
        return (), ""
    i = tuple(int(j) for j in np.unravel_index(np.argmax(np.where(bad, score, -np.inf)),
                                               bad.shape))
    return i, f" at index {i}"


def _ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a / np.where(b > 0, b, 1.0)


def check_symmetric(name: str, M, *, rtol: float = SYM_RTOL) -> np.ndarray:
    """Return ``M`` (..., n, n) symmetrised, or raise ``ValueError`` naming ``name``.

    Each matrix of a stack is judged against its own scale: ``max |M - M^T| <= rtol * max |M|``
    is round-off and is removed (``(M + M^T) / 2``); anything larger is refused with the size of
    the asymmetry. Scaling ``M`` by any positive factor never changes the verdict.
    """
    M = as_array(name, M)
    if M.ndim < 2 or M.shape[-1] != M.shape[-2]:
        raise ValueError(f"{name} must be a square matrix, got shape {M.shape}")
    Mt = np.swapaxes(M, -1, -2)
    asym = np.max(np.abs(M - Mt), axis=(-1, -2), initial=0.0)
    scale = np.max(np.abs(M), axis=(-1, -2), initial=0.0)
    bad = asym > rtol * scale
    if np.any(bad):
        i, where = _worst(bad, _ratio(asym, scale))
        raise ValueError(
            f"{name} must be symmetric{where}: max |{name} - {name}^T| = {asym[i]:.3g} "
            f"exceeds {rtol:.0e} * max |{name}| = {rtol * scale[i]:.3g}")
    return 0.5 * (M + Mt)


def check_psd(name: str, M: np.ndarray, *, tol: float = 1e-9,
              sym_rtol: float = SYM_RTOL) -> np.ndarray:
    """Check that ``M`` (..., n, n) is symmetric positive semi-definite; return it symmetrised.

    Symmetry as in :func:`check_symmetric`. Definiteness is relative to each matrix's own
    scale: the smallest eigenvalue must be ``>= -tol * max |eigenvalue|``, so ``c M`` passes
    exactly when ``M`` does, for any ``c > 0`` (1e-12 I is as PSD as I). Raises ``ValueError``
    naming ``name``.
    """
    M = check_symmetric(name, M, rtol=sym_rtol)
    eig = np.linalg.eigvalsh(M)
    lo, hi = eig[..., 0], np.max(np.abs(eig), axis=-1, initial=0.0)
    bad = lo < -tol * hi
    if np.any(bad):
        i, where = _worst(bad, _ratio(-lo, hi))
        raise ValueError(f"{name} must be positive semi-definite{where} (smallest eigenvalue "
                         f"{lo[i]:.3g}, largest magnitude {hi[i]:.3g})")
    return M


def check_pd(name: str, M: np.ndarray, *, sym_rtol: float = SYM_RTOL) -> np.ndarray:
    """Check that ``M`` (..., n, n) is symmetric positive definite; return it symmetrised.

    Definite means that the Cholesky factorisation of the (symmetrised) matrix exists in
    floating point, LAPACK's own test: independent of the scale of ``M`` (1e-12 I passes as I
    does) and of its spread (diag(1e-8, 1e8) passes), while a zero, singular or indefinite
    matrix fails. Raises ``ValueError`` naming ``name``.
    """
    M = check_symmetric(name, M, rtol=sym_rtol)
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        stack = M.reshape(-1, *M.shape[-2:])
        bad = np.array([not _has_cholesky(Mi) for Mi in stack]).reshape(M.shape[:-2])
        i, where = _worst(bad, np.zeros(bad.shape))
        lo = np.linalg.eigvalsh(M[i])[0]
        raise ValueError(f"{name} must be positive definite{where} (smallest eigenvalue "
                         f"{lo:.3g})") from None
    return M


def _has_cholesky(M: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return False
    return True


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
    try:
        ok = not isinstance(value, bool) and float(value).is_integer() and int(value) >= 1
    except (TypeError, ValueError, OverflowError):  # 'abc', None, inf, nan
        ok = False
    if not ok:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def wrap_angle(theta):
    """Wrap angles (radians, a float or an array) to [-pi, pi).

    Plain arithmetic, no ``np.asarray``: numba compiles it to scalar operations inside the
    pendulum's compiled kernels (an array conversion there allocates per call and was measured
    to halve the compiled rollouts' speed).
    """
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def resolve_horizon(horizon, sim=None, env=None) -> int:
    """The episode length T (steps) an algorithm works on, in one place for all of them:
    ``horizon`` when given, else the simulator's ``horizon`` attribute, else the Gymnasium
    env's ``spec.max_episode_steps``. ``ValueError`` when none of them says."""
    if horizon is None:
        horizon = getattr(sim, "horizon", None) if sim is not None else None
    if horizon is None and env is not None:
        spec = getattr(env, "spec", None)
        horizon = getattr(spec, "max_episode_steps", None) if spec is not None else None
    if horizon is None:
        raise ValueError("horizon must be given: the env has no 'horizon' attribute and no "
                         "max_episode_steps")
    return check_horizon("horizon", horizon)
