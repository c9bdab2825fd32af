"""Training checkpoints of :class:`~gpslab.algos.MDGPS`: everything the next iteration depends on
besides the policy file, so that :meth:`MDGPS.resume` (the base class's) continues an
interrupted run as if it had not stopped (same seed: the same samples, fits and policy).

A checkpoint is an ordinary MDGPS policy file (``MDGPS.load`` reads it and ignores the rest)
with extra arrays under ``train.`` and a ``training`` object in the JSON results:

- ``train.ctrl<c>.{K,k,x_ref,u_ref,cov}``: the local controllers, when the next iteration
  uses them (off-policy sampling, ``variant="trajopt"``, or before the first iteration; an
  on-policy MDGPS iteration makes new ones from the network before it reads any);
- ``train.eta``, ``train.step_mult``, ``train.dual``, ``train.x0s``: per-condition duals, step
  multipliers, Algorithm 3's lambda and the current starts (continuing conditions move);
- ``train.samples.{X,U,keep}``: the last iteration's samples (C, S, T+1, n), (C, S, T, m) and
  their usable mask (C, S) as 0/1, and ``train.prev_obj`` (C,): the step-size rule's
  expected cost of the last linearisation under the last model. The previous iteration's
  fitted dynamics (two (T, n, n) arrays per condition, most of a large model's checkpoint) are
  not stored: they are refitted from these samples with the restored dynamics prior, the
  same computation on the same inputs;
- ``train.dyn_prior.*`` / ``train.pol_prior.*``: the GMM priors' kept trajectories and mixtures
  (weights, means, covariances; the precisions are recomputed as scikit-learn computes them);
- JSON ``training``: the random streams (numpy ``bit_generator`` states), the progress.csv rows
  written, the initial controllers' info and transitions.

:class:`gpslab.algos.base.BaseAlgorithm` writes it (atomically) and reads it back; this module
says what is in it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.algos.mdgps.dynamics import GMMPrior
from gpslab.algos.mdgps.iteration import IterationData
from gpslab.lq import LinearGaussianController
from gpslab.serialization import PolicyFileError

__all__ = ["MDGPSPersistence"]



def _check_arrays(arrays: dict[str, np.ndarray], model, C: int, where: str) -> None:
    """Every ``train.`` array is float64 of the shape this model's training state has (an
    edited header cannot turn gains into integers or change a size unnoticed)."""
    T, n, m = model.horizon, model.state_dim, model.action_dim
    S = model.settings.samples_per_condition
    fixed = {"train.eta": (C,), "train.step_mult": (C,), "train.dual": (C, T),
             "train.x0s": (C, n), "train.prev_obj": (C,), "train.samples.X": (C, S, T + 1, n),
             "train.samples.U": (C, S, T, m), "train.samples.keep": (C, S)}
    per = {"K": (T, m, n), "k": (T, m), "x_ref": (T + 1, n), "u_ref": (T, m), "cov": (T, m, m)}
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


class MDGPSPersistence:
    """The policy file and the training state of :class:`~gpslab.algos.MDGPS` (mixed into it;
    :class:`~gpslab.algos.base.BaseAlgorithm` writes and reads them)."""

    # -- state made both at construction and on resume -------------------------------------------
    def _setup_sampler(self) -> None:
        """``sampler="ray"``: the simulator's steps on Ray workers (:mod:`gpslab.ray_sim`)."""
        if self.settings.sampler == "ray":
            from gpslab.ray_sim import use_ray

            use_ray(self.sim, self.env, workers=self.settings.ray_workers,
                    address=self.settings.ray_address)

    def _setup_priors(self) -> None:
        # one prior for all conditions, keeping the newest max_samples trajectories of each
        # (the rows of an update are grouped by trajectory, so a capacity of fewer than C * S
        # would drop whole conditions)
        s, C = self.settings, self.x0s.shape[0]
        prior = dict(max_clusters=s.max_clusters, min_samples_per_cluster=s.min_samples_per_cluster,
                     max_samples=s.max_samples * C, strength=s.prior_strength, max_iter=30)
        self._dyn_prior = GMMPrior(seed=self.seed, **prior)
        self._pol_prior = GMMPrior(seed=None if self.seed is None else self.seed + 1, **prior)

    # -- the training state -----------------------------------------------------------------------
    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The arrays (``train.`` prefixed) and the JSON object of the training state."""
        arrays: dict[str, np.ndarray] = {"train.eta": self.eta, "train.step_mult": self.step_mult,
                                         "train.dual": self.dual, "train.x0s": self.x0s}
        if self._controllers_needed():
            for c, ctrl in enumerate(self.controllers):
                arrays.update(ctrl.to_arrays(f"train.ctrl{c}."))
        if any(prev is not None for prev in self._prev):
            X, U, keep = self._last_samples
            arrays.update({"train.samples.X": X, "train.samples.U": U,
                           "train.samples.keep": keep.astype(np.float64),
                           "train.prev_obj": np.array([np.nan if p is None else p[1]
                                                       for p in self._prev])})
        priors = {}
        for name in ("dyn_prior", "pol_prior"):
            a, priors[name] = getattr(self, "_" + name).state(f"train.{name}.")
            arrays.update(a)
        teacher = getattr(self, "_teacher", None)
        if teacher is not None and teacher.rows:
            arrays.update({"train.teacher.obs": teacher.obs, "train.teacher.u": teacher.u})
        meta = {"conditions": int(self.x0s.shape[0]),
                "has_prev": [prev is not None for prev in self._prev], "priors": priors,
                "rng": self._train_rng.bit_generator.state,
                "policy_rng": self.policy._rng.bit_generator.state,
                "log_rows": int(self._log_rows), "init_transitions": int(self.init_transitions),
                "planning_transitions": int(self.planning_transitions),
                "init_planning_transitions": int(self.init_planning_transitions),
                "teacher": None if teacher is None else teacher.state(),
                "init_info": self.init_info}
        return arrays, meta

    def _restore_training_state(self, arrays: dict[str, np.ndarray], training: dict[str, Any],
                                where: str) -> None:
        """Put the training state of the checkpoint ``where`` back (this model was loaded
        from it); :class:`PolicyFileError` naming what does not fit."""
        C = training.get("conditions")
        if not isinstance(C, int) or isinstance(C, bool) or C < 1:
            raise PolicyFileError(f"{where}: training state has no valid 'conditions' count")
        _check_arrays(arrays, self, C, where)
        try:
            for key in ("x0s", "eta", "step_mult", "dual"):
                setattr(self, key, np.array(arrays[f"train.{key}"], dtype=float))
            self.controllers = [LinearGaussianController.from_arrays(arrays, f"train.ctrl{c}.")
                                for c in range(C)] if "train.ctrl0.K" in arrays else []
            self._setup_sampler()
            self._setup_priors()
            for name in ("dyn_prior", "pol_prior"):
                getattr(self, "_" + name).restore(arrays, training["priors"][name],
                                                  f"train.{name}.")
            self._prev = [None] * C
            if any(training["has_prev"]):
                if "train.samples.X" not in arrays:
                    raise ValueError("it keeps the previous models whole, not the samples that "
                                     "rebuild them (written before checkpoints kept samples): "
                                     "resume it with the version that wrote it")
                X, U = (np.array(arrays[f"train.samples.{k}"], dtype=float) for k in "XU")
                keep = arrays["train.samples.keep"] > 0.5
                self._last_samples = (X, U, keep)
                it = IterationData(self.iteration_count - 1, None, X=X, U=U, keep=keep)
                infos, obj = self._condition_infos(it), arrays["train.prev_obj"]
                self._prev = [(infos[c], float(obj[c])) if has else None
                              for c, has in enumerate(training["has_prev"])]
            self._train_rng = np.random.default_rng()
            self._train_rng.bit_generator.state = training["rng"]
            self.policy._rng.bit_generator.state = training["policy_rng"]
            self._log_rows = int(training["log_rows"])
            self.init_transitions = int(training["init_transitions"])
            self.init_info = list(training["init_info"])
            # files from before the two counts: the init's transitions were planning ones
            # unless it ran the env's own controller or none
            own = self.settings.init in ("baseline", "modelfree")
            self.planning_transitions = int(training.get(
                "planning_transitions", 0 if own else self.init_transitions))
            self.init_planning_transitions = int(training.get("init_planning_transitions",
                                                              self.planning_transitions))
            self._setup_teacher()
            if self._teacher is not None and training.get("teacher"):
                self._teacher.restore(training["teacher"])
            if self._teacher is not None and "train.teacher.u" in arrays:
                obs, u = (np.array(arrays[f"train.teacher.{k}"], dtype=float)
                          for k in ("obs", "u"))
                if obs.shape != (u.shape[0], self.policy.obs_dim) or \
                        u.shape != (obs.shape[0], self.action_dim):
                    raise ValueError(f"teacher rows of shapes {obs.shape} and {u.shape}")
                self._teacher.obs, self._teacher.u = obs, u
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: the training state does not load: {exc!r}") from exc
        if self.x0s.shape != (C, self.state_dim) or \
                (self._controllers_needed() and len(self.controllers) != C):
            raise PolicyFileError(f"{where}: the training state does not fit the env "
                                  f"({C} conditions of state size {self.x0s.shape[-1]}, env "
                                  f"state size {self.state_dim})")
        self._iterations_left = max(0, self.settings.iterations - self.iteration_count)

    def _controllers_needed(self) -> bool:
        """Whether the next iteration reads the current local controllers (it samples them,
        or they are the C-step's references)."""
        s = self.settings
        return (s.variant == "trajopt" or self.iteration_count == 0
                or not (s.on_policy or s.teacher == "mpc"))

    # -- the policy file --------------------------------------------------------------------------
    def _get_arrays(self) -> dict[str, np.ndarray]:
        out = self.policy.to_arrays("policy.")
        out.update({"x0s": self.x0s, "action_low": self.action_low,
                    "action_high": self.action_high})
        return out

    def _extra_metadata(self) -> dict[str, Any]:
        out = {"policy": self.policy.config(), "obs_dim": self.obs_dim,
               "state_dim": self.state_dim, "action_dim": self.action_dim,
               "horizon": self.horizon, "history": self.history,
               "iteration_count": self.iteration_count}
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
