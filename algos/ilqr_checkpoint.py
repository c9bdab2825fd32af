"""Training checkpoints of :class:`~gpslab.algos.ILQR`: the policy file plus the state of the
``learn`` loop between two iterations (:class:`LoopState`), so that ``ILQR.resume`` continues an
interrupted run as if it had not stopped (the same trajectory, gains, history and transition
count, to rounding: the optimiser is deterministic).

A checkpoint is an ILQR policy file (the tensors and ``results`` of ``ILQR.save``) with extra
tensors under ``train.`` and a ``training`` object in the JSON results:

- ``train.x_lin`` (T+1, n): the trajectory the next LQ approximation is taken along;
  ``train.k_warm`` (T, m): the box QP's warm start;
- ``train.lq.<field>``: the LQ approximation along ``x_lin`` while it is still valid (after a
  rejected step; saved, not recomputed, so that no transition is counted twice);
  ``train.fresh.K`` / ``train.fresh.k``: the last backward pass's gains along the current
  trajectory (the final gains reuse them);
- ``train.prev.*``: the trajectory before the last accepted step (``x_bar``, ``u_bar``,
  ``k_warm``, its ``lq.*`` and ``fresh.*``), kept to undo a step into non-finite derivatives;
- JSON ``training``: ``iteration`` (completed), ``finished``, ``lambda`` and ``dlam`` (the
  schedule), ``first_tracking``, ``n_accepted``, ``all_nonfinite``, ``total_timesteps`` (the
  budget of the interrupted ``learn``), ``elapsed_s``, ``setup_timesteps``, ``log_rows``
  (``progress.csv`` rows up to this iteration), ``rng`` (``self.rng``'s bit generator state),
  ``lq`` / ``prev``: which of the parts above are present, with their scalars.

:meth:`gpslab.algos.base.BaseAlgorithm.save_checkpoint` writes it atomically (temp file, fsync,
rename) after every iteration that leaves the run resumable, and once more, ``finished``, with
the final gains: a run killed at any moment leaves the last completed iteration's checkpoint
intact; :meth:`~gpslab.algos.base.BaseAlgorithm.resume` reads it back. ``ILQR.load`` reads a
finished run's checkpoint as a policy and refuses an unfinished one (its feedback gains are not
computed yet).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from gpslab.lq import _LQ_SHAPES, LQApproximation
from gpslab.serialization import PolicyFileError

__all__ = ["AcceptedStep", "ILQRPersistence", "LoopState"]

#: stop reasons after which a run is not finished: its checkpoint stays resumable
INTERRUPTIONS = ("callback", "total_timesteps", "deadline")
_LQ_FIELDS = tuple(name for name, _ in _LQ_SHAPES)


@dataclasses.dataclass
class AcceptedStep:
    """The nominal trajectory before the last accepted step, and what the loop knew about it,
    kept to undo that step when it leads into non-finite derivatives (shapes: T steps, n
    states, m controls)."""

    x_bar: np.ndarray  #: (T+1, n)
    u_bar: np.ndarray  #: (T, m)
    cost: float
    lq: LQApproximation | None  #: the approximation along x_bar, None: not computed
    fresh: tuple[np.ndarray, np.ndarray] | None  #: (K, k) of a backward pass along it
    k_warm: np.ndarray  #: (T, m) the box QP's warm start


@dataclasses.dataclass
class LoopState:
    """Where :meth:`ILQR.learn` stands after ``iteration`` completed iterations (shapes: T
    steps, n states, m controls). The model itself holds the rest: ``x_bar``, ``u_bar``,
    ``cost``, ``lam``, ``history``, ``num_timesteps``. The fields after ``finished`` belong to
    one ``learn`` call and are not saved."""

    iteration: int
    x_lin: np.ndarray  #: (T+1, n) the trajectory the next LQ approximation is taken along
    k_warm: np.ndarray  #: (T, m) warm start of the box QP
    lq: LQApproximation | None = None  #: the approximation along x_lin, None: to compute
    fresh: tuple[np.ndarray, np.ndarray] | None = None  #: (K, k) along (x_bar, u_bar)
    prev: AcceptedStep | None = None  #: before the last accepted step
    first_tracking: bool = False  #: the next iteration tracks a Trajectory init's states
    n_accepted: int = 0
    all_nonfinite: bool = False  #: no finite line-search candidate in the last iteration
    total_timesteps: int | None = None  #: the budget of the learn call
    elapsed_s: float = 0.0  #: training time so far (s)
    finished: bool = False  #: the run stopped for good (converged, lambda_max, max_iter)
    # -- this learn call's, not saved
    stop: str | None = None  #: why the loop ends (``stop_reason``); None: it goes on
    callback: Any = None  #: the converted SB3 callback
    log_interval: int = 1  #: dump the logger every that many iterations
    deadline: float | None = None  #: ``time.perf_counter()`` after which no iteration starts
    t_start: float = 0.0  #: ``time.perf_counter()`` at which the run (less elapsed_s) began

    @classmethod
    def start(cls, model, total_timesteps: int | None) -> LoopState:
        """The state before the first iteration of a ``learn``."""
        lin = model._lin_x
        return cls(0, lin if lin is not None else model.x_bar,
                   np.zeros((model.horizon, model.action_dim)), first_tracking=lin is not None,
                   total_timesteps=total_timesteps)


# -- writing ---------------------------------------------------------------------------------
def _lq_arrays(lq: LQApproximation | None, prefix: str) -> tuple[dict[str, np.ndarray], Any]:
    if lq is None:
        return {}, None
    return ({f"{prefix}{k}": getattr(lq, k) for k in _LQ_FIELDS if getattr(lq, k) is not None},
            {"l_final": lq.l_final})


def _fresh_arrays(fresh, prefix: str) -> dict[str, np.ndarray]:
    return {} if fresh is None else {f"{prefix}K": fresh[0], f"{prefix}k": fresh[1]}


def _prev_parts(prev: AcceptedStep | None) -> tuple[dict[str, np.ndarray], Any]:
    if prev is None:
        return {}, None
    arrays = {"train.prev.x_bar": prev.x_bar, "train.prev.u_bar": prev.u_bar,
              "train.prev.k_warm": prev.k_warm}
    lq_arrays, lq_meta = _lq_arrays(prev.lq, "train.prev.lq.")
    arrays.update(lq_arrays)
    arrays.update(_fresh_arrays(prev.fresh, "train.prev.fresh."))
    return arrays, {"cost": float(prev.cost), "lq": lq_meta, "fresh": prev.fresh is not None}


def training_state(model, st: LoopState) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The tensors (``train.`` prefixed) and the JSON object of ``model``'s loop state."""
    arrays = {"train.x_lin": st.x_lin, "train.k_warm": st.k_warm}
    lq_arrays, lq_meta = _lq_arrays(st.lq, "train.lq.")
    arrays.update(lq_arrays)
    arrays.update(_fresh_arrays(st.fresh, "train.fresh."))
    prev_arrays, prev_meta = _prev_parts(st.prev)
    arrays.update(prev_arrays)
    meta = {"iteration": int(st.iteration), "finished": bool(st.finished),
            "lambda": float(model.lam), "dlam": float(model._dlam),
            "first_tracking": bool(st.first_tracking), "n_accepted": int(st.n_accepted),
            "all_nonfinite": bool(st.all_nonfinite),
            "total_timesteps": None if st.total_timesteps is None else int(st.total_timesteps),
            "elapsed_s": float(st.elapsed_s), "setup_timesteps": int(model._setup_timesteps),
            "log_rows": int(model._log_rows), "rng": model.rng.bit_generator.state,
            "lq": lq_meta, "fresh": st.fresh is not None, "prev": prev_meta}
    return arrays, meta


# -- reading ---------------------------------------------------------------------------------
def _expected_shapes(T: int, n: int, m: int) -> dict[str, tuple[int, ...]]:
    """Every ``train.`` tensor a checkpoint of this size may hold, with its shape."""
    sizes = {"T1n": (T + 1, n), "Tm": (T, m), "Tnn": (T, n, n), "Tnm": (T, n, m), "Tn": (T, n),
             "Tmm": (T, m, m), "Tmn": (T, m, n), "n": (n,), "nn": (n, n), "T": (T,),
             "Tnnn": (T, n, n, n), "Tnmm": (T, n, m, m), "Tnmn": (T, n, m, n)}
    out = {"train.x_lin": (T + 1, n), "train.k_warm": (T, m), "train.prev.x_bar": (T + 1, n),
           "train.prev.u_bar": (T, m), "train.prev.k_warm": (T, m)}
    for pre in ("train.", "train.prev."):
        out.update({f"{pre}fresh.K": (T, m, n), f"{pre}fresh.k": (T, m)})
        out.update({f"{pre}lq.{name}": sizes[key] for name, key in _LQ_SHAPES})
    return out


def _check_arrays(arrays: dict[str, np.ndarray], model, where: str) -> None:
    """Every ``train.`` tensor is float64 of the shape this model's loop state has (an edited
    header cannot turn gains into integers or change a size unnoticed)."""
    want = _expected_shapes(model.horizon, model.state_dim, model.action_dim)
    for key, a in arrays.items():
        if not key.startswith("train."):
            continue
        if key not in want:
            raise PolicyFileError(f"{where}: unexpected array {key!r} in an ILQR checkpoint")
        if a.dtype != np.float64:
            raise PolicyFileError(f"{where}: array {key!r} has dtype {a.dtype}, expected float64")
        if a.shape != want[key]:
            raise PolicyFileError(f"{where}: array {key!r} has shape {a.shape}, expected "
                                  f"{want[key]}")


def _get(arrays: dict[str, np.ndarray], key: str, where: str) -> np.ndarray:
    if key not in arrays:
        raise PolicyFileError(f"{where}: the training state lacks array {key!r}")
    return np.array(arrays[key], dtype=float)  # a writable copy


def _lq(arrays, meta, prefix: str, where: str) -> LQApproximation | None:
    if meta is None:
        return None
    if not isinstance(meta, dict) or not isinstance(meta.get("l_final"), (int, float)):
        raise PolicyFileError(f"{where}: the training state's {prefix[:-1]!r} has no l_final")
    fields = {k: np.array(arrays[prefix + k], dtype=float) for k in _LQ_FIELDS
              if prefix + k in arrays}
    required = [f.name for f in dataclasses.fields(LQApproximation)
                if f.default is dataclasses.MISSING]
    missing = [prefix + k for k in required if k not in fields]
    if missing:
        raise PolicyFileError(f"{where}: the training state lacks arrays {missing}")
    return LQApproximation(**fields, l_final=float(meta["l_final"]))


def _fresh(arrays, present, prefix: str, where: str):
    if not present:
        return None
    return _get(arrays, prefix + "K", where), _get(arrays, prefix + "k", where)


def _prev(arrays, meta, where: str) -> AcceptedStep | None:
    if meta is None:
        return None
    return AcceptedStep(_get(arrays, "train.prev.x_bar", where),
                        _get(arrays, "train.prev.u_bar", where), float(meta["cost"]),
                        _lq(arrays, meta["lq"], "train.prev.lq.", where),
                        _fresh(arrays, meta["fresh"], "train.prev.fresh.", where),
                        _get(arrays, "train.prev.k_warm", where))


def _loop_state(arrays, train: dict[str, Any], where: str, max_iter: int) -> LoopState:
    iteration = train["iteration"]
    if isinstance(iteration, bool) or not isinstance(iteration, int) or not (
            0 <= iteration <= max_iter):
        raise PolicyFileError(f"{where}: training state 'iteration' must be an integer in "
                              f"[0, max_iter={max_iter}], got {iteration!r}")
    total = train["total_timesteps"]
    return LoopState(iteration, _get(arrays, "train.x_lin", where),
                     _get(arrays, "train.k_warm", where),
                     lq=_lq(arrays, train["lq"], "train.lq.", where),
                     fresh=_fresh(arrays, train["fresh"], "train.fresh.", where),
                     prev=_prev(arrays, train["prev"], where),
                     first_tracking=bool(train["first_tracking"]),
                     n_accepted=int(train["n_accepted"]),
                     all_nonfinite=bool(train["all_nonfinite"]),
                     total_timesteps=None if total is None else int(total),
                     elapsed_s=float(train["elapsed_s"]), finished=bool(train["finished"]))


def restore_training_state(model, arrays: dict[str, np.ndarray], train: dict[str, Any],
                           where: str) -> LoopState:
    """Check the checkpoint's training state against ``model`` (made by ``load``), put its
    scalars into the model and return the loop state ``learn`` continues from."""
    _check_arrays(arrays, model, where)
    try:
        st = _loop_state(arrays, train, where, model.settings.max_iter)
        model.lam, model._dlam = float(train["lambda"]), float(train["dlam"])
        model._setup_timesteps = int(train["setup_timesteps"])
        model._log_rows = int(train["log_rows"])
        model.rng.bit_generator.state = train["rng"]
    except PolicyFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyFileError(f"{where}: the training state does not load: {exc!r}") from exc
    model.n_iter = st.iteration
    # JSON holds NaN (no alpha at iteration 0, no ratio of a rejected step) as null
    model.history = [{k: math.nan if v is None else v for k, v in h.items()}
                     for h in model.history]
    return st


class ILQRPersistence:
    """The ILQR part of checkpoints (mixed into :class:`~gpslab.algos.ILQR`; writing, reading
    and ``resume`` are :class:`gpslab.algos.base.BaseAlgorithm`'s)."""

    #: set while ``learn`` runs: the loop state a checkpoint saves
    _loop: LoopState | None = None
    #: set by ``resume``: the loop state the next ``learn`` continues from
    _resume_state: LoopState | None = None

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None, **kwargs):
        """:meth:`gpslab.algos.base.BaseAlgorithm.load`, refusing the checkpoint of an
        unfinished run (its feedback gains are computed only when the run ends)."""
        model = super().load(path, env=env, **kwargs)
        train = model._file_training
        if isinstance(train, dict) and not train.get("finished"):
            raise PolicyFileError(
                f"{str(path)!r} is the checkpoint of an unfinished ILQR run (iteration "
                f"{train.get('iteration')} of at most {model.settings.max_iter}); its feedback "
                "gains are not computed yet: continue it with ILQR.resume(path, env) or "
                "gps-train resume=<run dir>, or load the run's policy file")
        return model

    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The running ``learn``'s loop state as checkpoint tensors and JSON (module docstring)."""
        if self._loop is None:
            raise ValueError("an ILQR checkpoint is written while learn() runs (checkpoint=...)")
        return training_state(self, self._loop)

    def _restore_training_state(self, arrays: dict[str, np.ndarray], training: dict[str, Any],
                                where: str) -> None:
        """Check a checkpoint's training state against this model (made by ``load``) and keep
        it for the next ``learn`` (:class:`gpslab.serialization.PolicyFileError` naming what is
        wrong)."""
        self._resume_state = restore_training_state(self, arrays, training, where)
