"""Training checkpoints of :class:`~gpslab.algos.MDGPS`: the policy file plus everything the
next iteration depends on, so that :meth:`MDGPS.resume` continues an interrupted run as if it
had not stopped (same seed: the same samples, fits and policy, to rounding).

A checkpoint is an ordinary MDGPS policy file (``MDGPS.load`` reads it and ignores the rest)
with extra arrays under ``train.`` and a ``training`` object in the JSON results:

- ``train.ctrl<c>.{K,k,x_ref,u_ref,cov}``: the local controllers;
- ``train.eta``, ``train.step_mult``, ``train.dual``, ``train.x0s``: per-condition duals, step
  multipliers, Algorithm 3's lambda and the current starts (continuing conditions move);
- ``train.prev<c>.*``: the previous iteration's fitted dynamics, start distribution and policy
  linearisation (the step-size rule compares against them);
- ``train.dyn_prior.*`` / ``train.pol_prior.*``: the GMM priors' kept trajectories and mixtures;
- JSON ``training``: the random streams (numpy ``bit_generator`` states), the iterations left,
  the initial controllers' info and transitions.

Written atomically (:func:`gpslab.serialization.save_arrays`: temp file, fsync, rename), so a
run killed while writing leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.lq import LinearGaussianController
from gpslab.serialization import PolicyFileError, load_arrays

__all__ = ["MDGPSPersistence", "checkpoint_path", "restore_training_state", "training_state"]

_TRAJ = ("Fm", "fv", "dyn_cov", "x_ref", "u_ref", "x0_mean", "x0_cov")


def training_state(model) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays (``train.`` prefixed) and the JSON object of ``model``'s training state."""
    arrays: dict[str, np.ndarray] = {"train.eta": model.eta, "train.step_mult": model.step_mult,
                                     "train.dual": model.dual, "train.x0s": model.x0s}
    for c, ctrl in enumerate(model.controllers):
        arrays.update(ctrl.to_arrays(f"train.ctrl{c}."))
    has_prev = []
    for c, prev in enumerate(model._prev):
        has_prev.append(prev is not None)
        if prev is None:
            continue
        info, pol = prev
        arrays.update({f"train.prev{c}.{k}": getattr(info, k) for k in _TRAJ})
        arrays.update(pol.to_arrays(f"train.prevpol{c}."))
    priors = {}
    for name in ("dyn_prior", "pol_prior"):
        a, meta = getattr(model, "_" + name).state(f"train.{name}.")
        arrays.update(a)
        priors[name] = meta
    meta = {"conditions": int(model.x0s.shape[0]), "has_prev": has_prev, "priors": priors,
            "rng": model._train_rng.bit_generator.state,
            "policy_rng": model.policy._rng.bit_generator.state,
            "init_transitions": int(model.init_transitions), "init_info": model.init_info}
    return arrays, meta


def _check_arrays(arrays: dict[str, np.ndarray], model, C: int, where: str) -> None:
    """Every ``train.`` array is float64 of the shape this model's training state has (an
    edited header cannot turn gains into integers or change a size unnoticed)."""
    T, n, m = model.horizon, model.state_dim, model.action_dim
    fixed = {"train.eta": (C,), "train.step_mult": (C,), "train.dual": (C, T),
             "train.x0s": (C, n)}
    per = {"K": (T, m, n), "k": (T, m), "x_ref": (T + 1, n), "u_ref": (T, m), "cov": (T, m, m),
           "Fm": (T, n, n + m), "fv": (T, n), "dyn_cov": (T, n, n), "x0_mean": (n,),
           "x0_cov": (n, n)}
    for key, a in arrays.items():
        if not key.startswith("train."):
            continue
        if a.dtype != np.float64:
            raise PolicyFileError(f"{where}: array {key!r} has dtype {a.dtype}, expected float64")
        want = fixed.get(key)
        if want is None and key.count(".") == 2 and not key.startswith(("train.dyn_prior.",
                                                                        "train.pol_prior.")):
            want = per.get(key.rsplit(".", 1)[1])
        if want is not None and a.shape != want:
            raise PolicyFileError(f"{where}: array {key!r} has shape {a.shape}, expected {want}")


def restore_training_state(model, path: str | os.PathLike) -> None:
    """Put the training state of the checkpoint ``path`` into ``model`` (made by ``load``)."""
    arrays, meta = load_arrays(path, kind=type(model).__name__)
    where = repr(str(path))
    train = (meta.get("results") or {}).get("training")
    if not isinstance(train, dict):
        raise PolicyFileError(f"{where} is a policy file without training state (written by "
                              f"save(), not a checkpoint); it cannot be resumed")
    if not isinstance(train.get("conditions"), int) or train["conditions"] < 1:
        raise PolicyFileError(f"{where}: training state has no valid 'conditions' count")
    _check_arrays(arrays, model, int(train["conditions"]), where)
    try:
        C = int(train["conditions"])
        model.x0s = np.array(arrays["train.x0s"], dtype=float)
        model.eta = np.array(arrays["train.eta"], dtype=float)
        model.step_mult = np.array(arrays["train.step_mult"], dtype=float)
        model.dual = np.array(arrays["train.dual"], dtype=float)
        model.controllers = [LinearGaussianController.from_arrays(arrays, f"train.ctrl{c}.")
                             for c in range(C)]
        model._setup_priors()
        model._prev = []
        for c, has in enumerate(train["has_prev"]):
            if not has:
                model._prev.append(None)
                continue
            a = {k: np.array(arrays[f"train.prev{c}.{k}"], dtype=float) for k in _TRAJ}
            info = model._make_traj_info(a["Fm"], a["fv"], a["dyn_cov"], a["x_ref"],
                                         a["u_ref"], a["x0_mean"], a["x0_cov"])
            pol = LinearGaussianController.from_arrays(arrays, f"train.prevpol{c}.")
            model._prev.append((info, pol))
        for name in ("dyn_prior", "pol_prior"):
            getattr(model, "_" + name).restore(arrays, train["priors"][name], f"train.{name}.")
        model._train_rng = np.random.default_rng()
        model._train_rng.bit_generator.state = train["rng"]
        model.policy._rng.bit_generator.state = train["policy_rng"]
        model.init_transitions = int(train["init_transitions"])
        model.init_info = list(train["init_info"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyFileError(f"{where}: the training state does not load: {exc!r}") from exc
    if model.x0s.shape != (C, model.state_dim) or len(model.controllers) != C:
        raise PolicyFileError(f"{where}: the training state does not fit the env "
                              f"({C} conditions of state size {model.x0s.shape[-1]}, env "
                              f"state size {model.state_dim})")
    model._iterations_left = max(0, model.settings.iterations - model.iteration_count)


def checkpoint_path(run_dir: str | os.PathLike) -> Path:
    """The checkpoint file of a gps-train run folder (or the file itself)."""
    p = Path(run_dir)
    return p / "checkpoint.safetensors" if p.is_dir() else p


class MDGPSPersistence:
    """Saving, loading and resuming of :class:`~gpslab.algos.MDGPS` (mixed into it)."""

    # -- persistence ------------------------------------------------------------------------------
    def save_checkpoint(self, path: str | os.PathLike) -> Path:
        """Write a training checkpoint: the policy file plus the whole training state
        (:mod:`gpslab.algos.mdgps.checkpoint`), atomically. :meth:`resume` continues from it;
        :meth:`load` reads it as a policy."""
        self._training = training_state(self)
        try:
            return self.save(path)
        finally:
            self._training = None

    @classmethod
    def resume(cls, path: str | os.PathLike, env: Any = None, *,
               checkpoint: str | os.PathLike | None = None, verbose: int = 0,
               log_dir: str | os.PathLike | None = None):
        """The model of a training checkpoint, ready to ``learn()`` the iterations its run had
        left (from the last completed iteration; the same seed gives the run it would have
        been). ``path``: the checkpoint file or a gps-train run folder holding
        ``checkpoint.safetensors``; ``checkpoint``: where to keep writing checkpoints (default
        the same file)."""
        path = checkpoint_path(path)
        model = cls.load(path, env=env)
        if model.sim is None:
            raise ValueError("resume needs the training env: pass env= (the saved env could "
                             "not be re-made)")
        restore_training_state(model, path)
        model.checkpoint = Path(path) if checkpoint is None else Path(checkpoint)
        model.verbose = int(verbose)
        model.log_dir = None if log_dir is None else str(log_dir)
        model._keep_log_rows = len(model.history)  # progress.csv continues after them
        return model

    def _get_arrays(self) -> dict[str, np.ndarray]:
        out = self.policy.to_arrays("policy.")
        out.update({"x0s": self.x0s, "action_low": self.action_low,
                    "action_high": self.action_high})
        if getattr(self, "_training", None) is not None:
            out.update(self._training[0])
        return out

    def _extra_metadata(self) -> dict[str, Any]:
        out = {"policy": self.policy.config(), "obs_dim": self.obs_dim,
               "state_dim": self.state_dim, "action_dim": self.action_dim,
               "horizon": self.horizon, "history": self.history,
               "iteration_count": self.iteration_count}
        if getattr(self, "_training", None) is not None:
            out["training"] = self._training[1]
        return out

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        from gpslab.algos.mdgps.policy import GaussianMLPPolicy

        res = metadata.get("results") or {}
        for key in ("x0s", "action_low", "action_high"):
            if key not in arrays:
                raise PolicyFileError(f"MDGPS file lacks array {key!r}")
        try:
            self.policy = GaussianMLPPolicy.from_arrays(res.get("policy") or {}, arrays,
                                                        "policy.")
        except (TypeError, ValueError, KeyError) as exc:
            raise PolicyFileError(f"MDGPS file: the policy does not load: {exc}") from exc
        env_obs_dim = getattr(self, "obs_dim", None) if self.sim is not None else None
        self.obs_dim = int(res.get("obs_dim", self.policy.obs_dim))
        m = int(res.get("action_dim", arrays["action_low"].shape[0]))
        if self.sim is not None and m != self.action_dim:
            raise ValueError(f"env has {self.action_dim} controls, the saved policy {m}")
        if env_obs_dim is not None and env_obs_dim != self.obs_dim:
            raise ValueError(f"env's observations have {env_obs_dim} entries, the saved policy "
                             f"takes {self.obs_dim}")
        if self.sim is not None and arrays["x0s"].shape[-1] != self.state_dim:
            raise ValueError(f"env has {self.state_dim} state entries, the saved conditions "
                             f"{arrays['x0s'].shape[-1]}")
        if self.sim is None:
            self.action_dim = m
            self.state_dim = int(res.get("state_dim", arrays["x0s"].shape[1]))
            self.action_low = np.asarray(arrays["action_low"], dtype=float)
            self.action_high = np.asarray(arrays["action_high"], dtype=float)
        self.x0s = np.asarray(arrays["x0s"], dtype=float)
        self.horizon = int(res.get("horizon", 1))
        self.history = list(res.get("history") or [])
        self.iteration_count = int(res.get("iteration_count", len(self.history)))
