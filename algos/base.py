"""The base class of every gpslab algorithm (ILQR, MPC, MDGPS, PPO): the algorithm contract.

It holds the plumbing every algorithm needs and nothing algorithmic: env handling (a Gymnasium
env, an env id or a bare :class:`gpslab.simulator.Simulator`), seeding, the SB3 logger,
callbacks (:mod:`gpslab.algos.callbacks`), ``get_env``, the pickle-free ``save`` / ``load``
on :mod:`gpslab.serialization`, and training checkpoints written and resumed once, here
(:meth:`BaseAlgorithm.save_checkpoint`, :meth:`BaseAlgorithm.resume`).

A subclass names itself in its class statement (``class ILQR(BaseAlgorithm, name="ilqr")``:
:mod:`gpslab.algos.registry`), names its settings dataclass in ``settings_class`` (a
:class:`gpslab.settings.Settings`; the instance is ``self.settings``, saved as JSON and given
back to the constructor on load), implements ``learn``, ``predict``,
:meth:`BaseAlgorithm._get_arrays` and :meth:`BaseAlgorithm._set_arrays`, and may refine what
``gps-train`` uses: :meth:`BaseAlgorithm.from_config`, :meth:`BaseAlgorithm.progress`,
:meth:`BaseAlgorithm.summary`, :meth:`BaseAlgorithm.plot_data`, and, to resume,
``checkpoint_file`` with :meth:`BaseAlgorithm._training_state` /
:meth:`BaseAlgorithm._restore_training_state` (docs/architecture.md).

The simulator is wrapped once in a :class:`gpslab.simulator.CountedSimulator` (``self.sim``):
every transition anything evaluates through it is counted there, and ``num_timesteps`` reads
that count.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.algos.callbacks import init_callback
from gpslab.algos.files import checkpoint_path, jsonable, remake_saved_env
from gpslab.algos.registry import REGISTRY
from gpslab.serialization import PolicyFileError, load_arrays, save_arrays
from gpslab.settings import Settings
from gpslab.simulator import Simulator, as_simulator, counted

__all__ = ["BaseAlgorithm"]

class BaseAlgorithm:
    """Common plumbing of gpslab algorithms (SB3 contract where it applies).

    Parameters
    ----------
    env : gymnasium.Env | str | Simulator | None
        The environment, its registered id (made with ``gymnasium.make(env, **env_kwargs)``)
        or an object implementing :class:`gpslab.simulator.Simulator` directly (e.g.
        :class:`gpslab.adapters.SimulatorAdapter`). ``None`` only when loading.
    env_kwargs : dict, optional
        Keyword arguments for ``gymnasium.make`` when ``env`` is an id.
    seed : int, optional
        Seeds ``self.rng`` (a ``numpy.random.Generator``) and the env's reset.
    verbose : int
        0 silent, 1 the logger prints each dump to stdout.
    tensorboard_log, log_dir : path, optional
        Folder for CSV and TensorBoard output of the logger (either name; ``log_dir`` wins).

    Attributes
    ----------
    env : the Gymnasium env (or None for a bare simulator), sim : the simulator behind it,
    env_id, env_kwargs : how to re-make the env on load (None when unknown),
    num_timesteps : int, simulator transitions evaluated so far (read from the counted
    simulator; every rollout, line search, finite difference and env derivative that simulates).
    """

    #: the settings dataclass of the algorithm (saved with the model)
    settings_class: type[Settings] = Settings
    #: the registry name (``algo.name``), given in the class statement
    name: str | None = None
    #: the training checkpoint's file name in a run folder; None: the algorithm keeps none
    checkpoint_file: str | None = None
    #: what ``progress()["done"]`` counts (shown by the progress bar and the resume log)
    progress_unit: str = "iterations"
    #: True for an algorithm that only steps the env (PPO): an env without the simulator
    #: interface is then accepted, with ``self.sim`` None
    simulator_optional: bool = False
    #: whether the algorithm differences states in R^n (finite differences, fitted dynamics):
    #: a simulator whose ``difference_error`` is set (a MuJoCo model with free or ball joints)
    #: is then refused with that message. A property where it depends on the settings (MPC's
    #: planner)
    needs_state_differences: bool = True

    def __init_subclass__(cls, name: str | None = None, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if name is not None:
            if not name.isidentifier():
                raise ValueError(f"an algorithm name must be an identifier, got {name!r}")
            cls.name = name
            REGISTRY[name] = cls

    def __init__(self, env: Any, *, env_kwargs: dict | None = None, seed: int | None = None,
                 verbose: int = 0, tensorboard_log: str | os.PathLike | None = None,
                 log_dir: str | os.PathLike | None = None):
        if seed is not None and (isinstance(seed, bool) or not float(seed).is_integer()):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        if not isinstance(verbose, (int, np.integer)) or verbose < 0:
            raise ValueError(f"verbose must be an integer >= 0, got {verbose!r}")
        self.verbose = int(verbose)
        self.tensorboard_log = None if tensorboard_log is None else str(tensorboard_log)
        self.log_dir = None if log_dir is None else str(log_dir)
        self.env_kwargs = dict(env_kwargs or {})
        self.env, self.sim, self.env_id = self._resolve_env(env, self.env_kwargs)
        why = getattr(self.sim, "difference_error", None) if self.sim is not None else None
        if why and self.needs_state_differences:
            raise ValueError(f"{type(self).__name__}: {why}")
        self._num_timesteps = 0
        self._logger = None
        self._vec_env = None

    # -- environment ------------------------------------------------------------------------------
    @classmethod
    def _resolve_env(cls, env: Any, env_kwargs: dict):
        """(gym env or None, simulator or None, env id or None) from the constructor's ``env``."""
        if env is None:
            return None, None, None
        if isinstance(env, str):
            import gymnasium

            import gpslab  # noqa: F401  (registers the gpslab/ ids)

            env = gymnasium.make(env, **env_kwargs)
        if not cls.simulator_optional and _steps_differ(env):
            raise ValueError(f"{cls.__name__} plans on the simulator inside the env, but this env's "
                             "step() acts differently (a wrapper marked steps_differ, e.g. the "
                             "SUPERball gait-residual env adds the gait to each action): use "
                             "the plain env, or an algorithm that only steps the env (ppo, sac)")
        try:
            sim = counted(as_simulator(env))
        except TypeError:  # no simulator interface: fine for an algorithm that only steps env
            if not cls.simulator_optional:
                raise
            sim = None
        gym_env = None
        try:
            import gymnasium

            if isinstance(env, gymnasium.Env):
                gym_env = env
            elif isinstance(getattr(env, "env", None), gymnasium.Env):  # e.g. SimulatorAdapter
                gym_env = env.env
        except ImportError:  # pragma: no cover
            pass
        env_id = None
        spec = getattr(gym_env, "spec", None)
        if spec is not None and getattr(spec, "id", None):
            env_id = spec.id
            try:
                env_kwargs.update(jsonable(dict(spec.kwargs or {})))
            except TypeError:  # kwargs that JSON cannot hold: the env cannot be re-made on load
                env_id = None
        return gym_env, sim, env_id

    @property
    def num_timesteps(self) -> int:
        """Simulator transitions evaluated (the counted simulator's total; the saved count for
        a model loaded without an env)."""
        return self.sim.num_transitions if self.sim is not None else self._num_timesteps

    @num_timesteps.setter
    def num_timesteps(self, value: int) -> None:
        if self.sim is not None:
            self.sim.num_transitions = int(value)
        else:
            self._num_timesteps = int(value)

    # -- the maps between the env's observations/actions and the simulator's states/controls --
    def states_from_observations(self, observation: np.ndarray) -> np.ndarray:
        """States (B, n) from observations (B, obs_dim) by the env's own map.

        Uses the simulator's ``state_from_observation`` (which may itself refuse, naming why),
        or takes the observation as the state where the simulator says it is one
        (``observation_is_state``). Anything else is an error: a state-feedback policy never
        guesses that an observation is a state. Pass states to :meth:`predict_state` instead
        (e.g. ``info["state"]`` or ``env.unwrapped.get_state()``).
        """
        sim = self.sim
        if sim is None:
            raise ValueError(f"this {type(self).__name__} has no env, so observations cannot be "
                             "mapped to simulator states; pass env= to load(), or call "
                             "predict_state(x) with states")
        sfo = getattr(sim, "state_from_observation", None)
        if callable(sfo) or getattr(sim, "observation_is_state", False):
            obs = self._check_observation(observation)
            x = np.asarray(sfo(obs), dtype=float) if callable(sfo) else obs
            want = obs.shape[:-1] + (int(sim.state_dim),)
            if x.shape != want:
                raise ValueError(f"observation gives states of shape {x.shape}, expected {want}")
            return x
        raise ValueError(f"{type(sim.sim).__name__} has no state_from_observation and does not "
                         "declare observation_is_state, so its observations cannot be taken as "
                         "simulator states; call predict_state(x) with states (e.g. "
                         "env.unwrapped.get_state()), or give the simulator that map")

    def _observation_shape(self) -> tuple[int, ...] | None:
        """The shape of one observation: the env's ``observation_space.shape`` (or the bare
        simulator's), None when neither declares one."""
        for holder in (self.env, getattr(self.sim, "sim", None), self.sim):
            shape = getattr(getattr(holder, "observation_space", None), "shape", None)
            if shape:
                return tuple(int(d) for d in shape)
        return None

    def _check_observation(self, observation) -> np.ndarray:
        """``observation`` as a float array of shape ``obs_shape`` or ``(B, *obs_shape)``;
        ``TypeError``/``ValueError`` naming ``observation`` and the expected shape otherwise
        (a wrong size used to give an action, or an IndexError, from the env's map)."""
        try:
            obs = np.asarray(observation, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"observation must be an array of numbers, got "
                            f"{type(observation).__name__}") from None
        shape = self._observation_shape()
        if shape is not None and (obs.ndim not in (len(shape), len(shape) + 1)
                                  or obs.shape[obs.ndim - len(shape):] != shape):
            one = "(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"
            raise ValueError(f"observation must have shape {one} or (B, {', '.join(map(str, shape))}) "
                             f"(the env's observation_space), got {obs.shape}")
        return obs

    def controls_to_actions(self, u: np.ndarray) -> np.ndarray:
        """Controls in simulator units (B, m) -> the env's actions, by its ``control_to_action``
        (identity when it has none, or when the model has no env)."""
        fn = getattr(self.sim, "control_to_action", None) if self.sim is not None else None
        return np.asarray(fn(u), dtype=float) if callable(fn) else u

    def actions_to_controls(self, a: np.ndarray) -> np.ndarray:
        """The env's actions (B, m) -> controls in simulator units (``action_to_control``)."""
        fn = getattr(self.sim, "action_to_control", None) if self.sim is not None else None
        return np.asarray(fn(a), dtype=float) if callable(fn) else np.asarray(a, dtype=float)

    # -- the contract gps-train uses ------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None):
        """The algorithm of a composed ``gps-train`` config (an OmegaConf node: ``algo``,
        ``seed``, ``verbose``, the experiment's ``init``/``conditions``) on ``env``, logging
        and checkpointing in ``run_dir``. Values are checked before any work starts
        (:class:`gpslab.algos.config.ConfigError` naming the key). Subclasses that need more
        of the config (an initialisation, conditions) override it."""
        from gpslab.algos.config import algo_settings, construct

        return construct(cls, env, algo_settings(cfg, cls), cfg, run_dir)

    @classmethod
    def resume_from_config(cls, cfg: Any, env: Any, run_dir: str | os.PathLike):
        """``gps-train resume=<run_dir>``: the model of the run's checkpoint
        (``run_dir / checkpoint_file``) on ``env``, logging into ``run_dir``."""
        return cls.resume(Path(run_dir) / cls.checkpoint_file, env=env,
                          verbose=int(cfg.verbose), log_dir=str(run_dir))

    def progress(self) -> dict[str, Any]:
        """How far training has come: ``done`` and ``total`` (None: open-ended) in
        ``progress_unit``, plus ``env_steps``; what the progress bar and the resume log show."""
        return {"done": 0, "total": None, "unit": self.progress_unit,
                "env_steps": int(self.num_timesteps)}

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable figures of the run (``summary.json``): at least ``env_steps``."""
        return {"env_steps": int(self.num_timesteps)}

    def plot_data(self) -> dict[str, Any]:
        """Arrays for the run's plots: ``x`` (T+1, n), ``u`` (T, m) of the result, optionally
        ``x_init``/``u_init`` and ``costs`` (per iteration); empty when there is nothing to plot."""
        return {}

    def get_env(self):
        """The training env as an SB3 ``VecEnv`` (a ``DummyVecEnv`` around the Gymnasium env),
        or None when the algorithm drives a bare simulator."""
        if self.env is None:
            return None
        if self._vec_env is None:
            from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

            env = self.env
            self._vec_env = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])
        return self._vec_env

    def _check_sim(self, sim: Simulator) -> None:
        """Hook for subclasses: validate a simulator given at load time."""

    # -- logger -----------------------------------------------------------------------------------
    @property
    def logger(self):
        """The SB3 ``Logger`` (made on first use by :func:`gpslab.logger.make_logger`)."""
        if self._logger is None:
            folder = self.log_dir or self.tensorboard_log
            if folder is None and self.verbose == 0:
                # nothing to write: SB3's configure() would still create a temporary folder
                from stable_baselines3.common.logger import Logger

                self._logger = Logger(folder=None, output_formats=[])
            else:
                from gpslab.logger import make_logger

                self._logger = make_logger(folder, verbose=self.verbose,
                                           keep_rows=getattr(self, "_keep_log_rows", None))
        return self._logger

    @property
    def _logging(self) -> bool:
        """Whether the logger writes anywhere (records are skipped otherwise, for speed).

        Does not create a silent logger (which would import stable-baselines3 and torch).
        """
        if self._logger is None and not (self.log_dir or self.tensorboard_log or self.verbose):
            return False
        return bool(self.logger.output_formats)

    def set_logger(self, logger) -> None:
        """Use an existing SB3 ``Logger`` (as SB3's ``set_logger``)."""
        self._logger = logger

    # -- callbacks --------------------------------------------------------------------------------
    def _init_callback(self, callback: Any, progress_bar: bool = False, total: int = 0):
        """``callback`` converted as SB3 does, ``init_callback(self)`` called
        (:func:`gpslab.algos.callbacks.init_callback`); ``progress_bar``: a bar over ``total``."""
        return init_callback(self, callback, progress_bar, total)

    # -- checkpoints ------------------------------------------------------------------------------
    #: set by :meth:`save_checkpoint` while it writes: (``train.`` arrays, JSON ``training``)
    _training: tuple[dict[str, np.ndarray], dict[str, Any]] | None = None
    #: the JSON ``training`` object of the file this model was loaded from (None: a policy file)
    _file_training: Any = None
    #: the logger rows (progress.csv) written so far; a resumed run keeps that many
    _log_rows: int = 0

    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """What a resumed run needs besides the policy file: float64 arrays (names prefixed
        ``train.``) and a JSON object. Subclasses that resume implement it."""
        raise NotImplementedError(f"{type(self).__name__} keeps no training checkpoint")

    def _restore_training_state(self, arrays: dict[str, np.ndarray], training: dict[str, Any],
                                where: str) -> None:
        """Check ``training`` (and the ``train.`` arrays) against this model, made by
        :meth:`load` from the checkpoint, and put it back so that ``learn`` continues the
        interrupted run; :class:`gpslab.serialization.PolicyFileError` naming what is wrong."""
        raise NotImplementedError(f"{type(self).__name__} keeps no training checkpoint")

    def save_checkpoint(self, path: str | os.PathLike | None = None) -> Path:
        """Write a training checkpoint (default: ``self.checkpoint``): the policy file of
        :meth:`save` plus :meth:`_training_state`, atomically (temp file, fsync, rename), so a
        run killed at any moment leaves the previous checkpoint whole. :meth:`resume`
        continues from it."""
        path = self.checkpoint if path is None else path
        if path is None:
            raise ValueError("save_checkpoint needs a path (no checkpoint= was given)")
        self._training = self._training_state()
        try:
            return self.save(path)
        finally:
            self._training = None

    @classmethod
    def _load_checkpoint(cls, path: Path, env: Any):
        """The model of a checkpoint file, before its training state is restored (the policy
        loader without the checks that refuse an unfinished run)."""
        return BaseAlgorithm.load.__func__(cls, path, env=env)

    @classmethod
    def resume(cls, path: str | os.PathLike, env: Any = None, *,
               checkpoint: str | os.PathLike | None = None, verbose: int = 0,
               log_dir: str | os.PathLike | None = None):
        """The model of a training checkpoint, ready to ``learn()`` what its run had left:
        from the last completed iteration, with the same random streams, so that the result is
        the uninterrupted run's. ``path``: the checkpoint, or a gps-train run folder holding
        ``checkpoint_file``; ``checkpoint``: where to keep writing checkpoints (default the
        same file); ``verbose``, ``log_dir`` as for the constructor (progress.csv continues
        after the rows the checkpoint had)."""
        if cls.checkpoint_file is None:
            raise ValueError(f"{cls.__name__} keeps no training checkpoint; it cannot resume")
        path = checkpoint_path(path, cls.checkpoint_file)
        model = cls._load_checkpoint(path, env)
        if model.sim is None and getattr(model, "env", None) is None:
            raise ValueError("resume needs the training env: pass env= (the saved env could "
                             "not be re-made)")
        training = model._file_training
        where = repr(str(path))
        if not isinstance(training, dict):
            raise PolicyFileError(f"{where} is a policy file without training state (written by "
                                  "save(), not a checkpoint); it cannot be resumed")
        model._restore_training_state(model._file_arrays, training, where)
        model._file_arrays = None
        model.checkpoint = Path(path) if checkpoint is None else Path(checkpoint)
        model.verbose = int(verbose)
        model.log_dir = None if log_dir is None else str(log_dir)
        model._keep_log_rows = model._log_rows  # progress.csv continues after them
        model._logger = None
        return model

    # -- persistence ------------------------------------------------------------------------------
    def _get_arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        raise NotImplementedError

    def _extra_metadata(self) -> dict[str, Any]:
        """JSON-serialisable results (not constructor args) saved with the model."""
        return {}

    def _hyperparameter_values(self) -> dict[str, Any]:
        return self.settings.to_dict()

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model as one pickle-free gpslab file (safetensors arrays + JSON header).

        Holds the arrays of :meth:`_get_arrays`, the hyperparameters, the env id and kwargs
        (when known, so :meth:`load` can re-make the env) and the results. Returns the path
        (``.safetensors`` added when ``path`` has no suffix).
        """
        results = self._extra_metadata()
        arrays = self._get_arrays()
        if self._training is not None:  # a checkpoint: the loop state beside the policy
            arrays = {**arrays, **self._training[0]}
            results = {**results, "training": self._training[1]}
        meta = {
            "class": type(self).__name__,
            "hyperparameters": jsonable(self._hyperparameter_values()),
            "env_id": self.env_id,
            "env_kwargs": jsonable(self.env_kwargs) if self.env_id else None,
            "seed": self.seed,
            "num_timesteps": int(self.num_timesteps),
            "results": jsonable(results),
        }
        return self._write_file(path, arrays, meta)

    def _write_file(self, path: str | os.PathLike, arrays: dict[str, np.ndarray],
                    meta: dict[str, Any]) -> Path:
        """Write ``arrays`` and the JSON ``meta`` of :meth:`save` to ``path`` (a safetensors
        file); a subclass with its own file format (PPO's zip) overrides this and
        :meth:`_read_file`, and the rest of save/load/resume stays shared."""
        return save_arrays(path, arrays, kind=type(self).__name__, metadata=meta)

    @classmethod
    def _read_file(cls, path: str | os.PathLike) -> tuple[dict[str, Any], Any]:
        """``(arrays, meta)`` of a file :meth:`_write_file` wrote, nothing in it executed;
        :class:`gpslab.serialization.PolicyFileError` for a missing, corrupt or foreign file."""
        return load_arrays(path, kind=cls.__name__)

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None, **kwargs):
        """Read a file written by :meth:`save`; no code from the file is executed.

        ``env`` replaces the saved env. ``kwargs`` override saved settings. Without ``env`` the
        env is re-made from the saved id and
        kwargs, but only for gpslab's own registered ids (a file cannot make Gymnasium import a
        module of its choosing) and only with plain scalar kwargs (path-like strings, e.g. an
        XML export folder, are dropped); otherwise the model loads without an env, with a
        warning. ``kwargs`` override saved hyperparameters. Raises
        :class:`gpslab.serialization.PolicyFileError` (a ``ValueError``) for a missing, corrupt
        or foreign file, or one whose metadata does not fit ``cls`` or ``env`` (its state, control
        or observation sizes); an ``env`` of another id than the saved one is warned about.
        """
        arrays, meta = cls._read_file(path)
        where = repr(str(path))
        if not isinstance(meta, dict) or not isinstance(meta.get("hyperparameters") or {}, dict):
            raise PolicyFileError(f"{where}: metadata is not a JSON object of the expected form")
        hyper = dict(meta.get("hyperparameters") or {})
        unknown = sorted(set(hyper) - set(cls.settings_class.field_names()))
        if unknown:
            raise PolicyFileError(f"{where}: unknown hyperparameters {unknown} for {cls.__name__}")
        hyper.update(kwargs)
        try:
            settings = cls.settings_class.from_dict(hyper)
        except (TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: saved hyperparameters do not fit "
                                  f"{cls.__name__}: {exc}") from exc
        env_kwargs = meta.get("env_kwargs") or {}
        if not isinstance(env_kwargs, dict):
            raise PolicyFileError(f"{where}: env_kwargs must be a JSON object")
        if env is None and meta.get("env_id"):
            env = remake_saved_env(meta["env_id"], env_kwargs)
        try:
            model = cls(env, env_kwargs=None, seed=meta.get("seed"), _init_setup_model=False,
                        settings=settings)
        except (TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: saved hyperparameters do not fit "
                                  f"{cls.__name__}: {exc}") from exc
        if model.env_id is None and meta.get("env_id") and env is None:
            model.env_id, model.env_kwargs = str(meta["env_id"]), dict(env_kwargs)
        saved_id = meta.get("env_id")
        if env is not None and saved_id and model.env_id and model.env_id != saved_id:
            # shapes are checked below (an error); a different env of the same shapes may be
            # meant (a transfer), so it is said, not refused
            warnings.warn(f"{where} was trained on {saved_id!r}, the env given is "
                          f"{model.env_id!r}", UserWarning, stacklevel=2)
        try:
            model.num_timesteps = int(meta.get("num_timesteps", 0))
            model._set_arrays(arrays, meta)
            model._file_training = (meta.get("results") or {}).get("training")
            # kept only for resume (the training arrays of a checkpoint)
            model._file_arrays = arrays if model._file_training is not None else None
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise PolicyFileError(f"{where}: arrays or results do not fit {cls.__name__}: "
                                  f"{exc}") from exc
        return model


def _steps_differ(env: Any) -> bool:
    """Whether a wrapper of ``env`` declares ``steps_differ = True``: its ``step`` does not act
    as the simulator inside (``env.unwrapped``'s ``step_state``) would on the same action."""
    e = env
    for _ in range(64):  # a wrapper chain (``.env`` links); a cycle cannot hang
        if e is None:
            break
        if getattr(type(e), "steps_differ", False):
            return True
        e = getattr(e, "env", None)
    return False
