"""The common part of gpslab's stable-baselines3 baselines (:class:`gpslab.algos.PPO`,
:class:`gpslab.algos.SAC`), the direct-policy-search side of thesis 4.3.

:class:`SB3Algorithm` is a thin wrapper: SB3's algorithm trains (its loop, callbacks, logger and
progress bar); :class:`gpslab.algos.base.BaseAlgorithm` gives the seed check, the env (a
Gymnasium env or its id), save/load and checkpoint/resume; this class adds what every SB3
baseline shares: the reset distribution of the GPS conditions (:class:`ConditionResets`), the
training copies of the env, the env-step count (SB3's, taken where the vectorised env is
stepped), ``learn`` with the checkpoint callback, ``predict``, ``from_config`` and the zip file
(:mod:`gpslab.algos.sb3_files`: SB3's own zip plus ``gpslab.json``, loaded without unpickling).

A subclass names its SB3 class and settings and implements :meth:`_build_model` (the SB3 model on
the vectorised env), :meth:`_build_policy` (the policy a file's metadata describes),
:meth:`_train_arrays` / :meth:`_extra_training` / :meth:`_restore_extra` (what its checkpoint
holds besides the policy: optimizer states, a replay buffer, a normaliser).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np

from gpslab.algos import sb3_files
from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.files import jsonable
from gpslab.serialization import PolicyFileError
from gpslab.validation import resolve_horizon

__all__ = ["ConditionResets", "SB3Algorithm"]


def _reset_options(options: Any) -> list[dict[str, Any]]:
    """``options`` as a list of dicts (copied); ``ValueError`` unless it is a non-empty one."""
    if isinstance(options, (list, tuple)) and options and all(isinstance(o, dict)
                                                              for o in options):
        return [dict(o) for o in options]
    raise ValueError(f"reset_options must be a non-empty list of dicts, got {options!r}")


class ConditionResets(gymnasium.Wrapper):
    """Resets to one of ``options`` (a list of ``reset`` options, e.g. ``{"state": x0}`` or
    SUPERball's ``{"face": 2}``), drawn uniformly: the reset distribution of the GPS conditions.

    The draw is seeded by the first ``reset(seed=...)`` (SB3 seeds each env copy); an explicit
    ``options`` argument to ``reset`` wins over the draw (evaluation from given starts).
    """

    def __init__(self, env: gymnasium.Env, options: list[dict[str, Any]]):
        super().__init__(env)
        self.reset_options = _reset_options(options)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options is None:
            options = self.reset_options[int(self._rng.integers(len(self.reset_options)))]
        return self.env.reset(seed=seed, options=options)


class SB3Algorithm(BaseAlgorithm):
    """A stable-baselines3 algorithm on a gpslab (or any Gymnasium) env, SB3-style.

    Parameters
    ----------
    env : gymnasium.Env or str
        The env (or its id, made with ``env_kwargs``); ``n_envs`` copies are made from its spec
        for training. ``None`` only when loading.
    settings : the subclass's settings, optional
        Keyword ``overrides`` replace single options (``PPO(env, total_timesteps=10_000)``).
    reset_options : list of dict, optional
        Reset distribution: each training episode starts from one of these (uniformly), as the
        GPS conditions; None: the env's own reset.
    seed : int, optional
        Seeds SB3 (torch, env resets, the reset draw): the same seed gives the same run on the
        same machine.
    verbose : int
        0 silent, 1 the logger prints each dump.
    log_dir, tensorboard_log : path, optional
        Folder of the CSV/TensorBoard logs (``progress.csv``).
    checkpoint : path, optional
        Where :meth:`learn` writes the training checkpoint, every ``checkpoint_freq`` env steps
        and at the end (default ``log_dir / "checkpoint.zip"``; none without either).

    Attributes
    ----------
    model : the SB3 model, or None for a policy loaded by :meth:`load`,
    policy : SB3's policy (what :meth:`predict` runs),
    horizon : int or None, the episode length of the training copies (None: the env has none),
    num_timesteps : env steps of training, counted by SB3 where the vectorised env is stepped,
    results : dict, what the run's reports keep in the file (e.g. ``learning_curve``),
    wall_time_s : float, seconds spent in :meth:`learn`.
    """

    #: the SB3 class's name (``"PPO"``): messages, and the zip's format ``gpslab-<name>``
    sb3_name: ClassVar[str] = ""
    #: checkpoint zip members besides policy.pth -> their keys among the loaded arrays
    train_members: ClassVar[dict[str, str]] = {}
    #: those of ``train_members`` a checkpoint may lack
    optional_members: ClassVar[tuple[str, ...]] = ()
    checkpoint_file = "checkpoint.zip"
    progress_unit = "env_steps"
    simulator_optional = True  # only steps the env: any Gymnasium env with Box spaces
    needs_state_differences = False

    def __init__(self, env: Any, settings: Any = None, *,
                 reset_options: list[dict[str, Any]] | None = None, seed: int | None = None,
                 verbose: int = 0, log_dir: str | os.PathLike | None = None,
                 tensorboard_log: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, env_kwargs: dict | None = None,
                 _init_setup_model: bool = True, **overrides: Any):
        cls = self.settings_class
        settings = cls() if settings is None else settings
        if not isinstance(settings, cls):
            raise TypeError(f"settings must be a {cls.__name__}, got {type(settings).__name__}")
        self.settings = settings.replace(**overrides) if overrides else settings
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        if env is not None and getattr(self.env, "spec", None) is None:
            raise ValueError(f"{self.sb3_name} needs an env made by gymnasium.make (its spec "
                             f"makes the training copies), got {type(env).__name__}")
        # the copies are made from the spec's own kwargs (env_kwargs is their JSON record)
        self._copy_kwargs = dict(self.env.spec.kwargs or {}) if self.env is not None else {}
        self.horizon = None
        if "horizon" in self._copy_kwargs or self.settings.horizon is not None:
            self.horizon = resolve_horizon(self.settings.horizon, self.sim, self.env)
        if "horizon" in self._copy_kwargs:  # the training episodes have the settings' length
            self._copy_kwargs["horizon"] = self.horizon
            if "horizon" in self.env_kwargs:
                self.env_kwargs["horizon"] = self.horizon
        self.reset_options = None if reset_options is None else _reset_options(reset_options)
        self.checkpoint = (Path(checkpoint) if checkpoint is not None else
                           Path(log_dir) / self.checkpoint_file if log_dir is not None else None)
        if self.checkpoint is not None:
            try:
                jsonable(self.reset_options)
            except TypeError as exc:
                raise ValueError(f"reset_options must be JSON values (numbers, strings, lists) "
                                 f"to be checkpointed: {exc}") from None
        if self.settings.bc_episodes and self.env is not None:  # refused now, not in learn()
            from gpslab.algos.sb3_warm_start import make_teacher

            make_teacher(self.settings.bc_teacher, self.env)
        self.results: dict[str, Any] = {}
        self.wall_time_s = 0.0
        self._updates = 0  # completed rollouts (PPO: updates; SAC: train_freq collections)
        self._learn_t0: float | None = None
        self.model = self.policy = None
        if _init_setup_model:
            self._setup_model()

    # -- training ---------------------------------------------------------------------------------
    def _make_env_copy(self):
        env = gymnasium.make(self.env.spec.id, **self._copy_kwargs)
        return ConditionResets(env, self.reset_options) if self.reset_options else env

    def _build_model(self, vec):
        """The SB3 model on the vectorised env ``vec`` (subclasses)."""
        raise NotImplementedError

    def _wrap_vec(self, vec):
        """Hook: a VecEnv wrapper of the training copies (PPO's reward normaliser)."""
        return vec

    def _setup_model(self) -> None:
        """SB3's model on ``n_envs`` seeded copies of the env (``self.model``); its vectorised
        env is what :meth:`get_env` returns."""
        if self.env is None:
            raise ValueError(f"{self.sb3_name} needs the training env: pass env=")
        from stable_baselines3.common.env_util import make_vec_env

        vec = make_vec_env(self._make_env_copy, n_envs=self.settings.n_envs, seed=self.seed)
        self.model = self._build_model(self._wrap_vec(vec))
        self.policy = self.model.policy
        self._vec_env = self.model.get_env()

    @property
    def num_timesteps(self) -> int:
        """Env steps of training so far (SB3's count, where the vectorised env is stepped; the
        saved count for a policy loaded by :meth:`load`)."""
        return int(self.model.num_timesteps) if self.model is not None else self._num_timesteps

    @num_timesteps.setter
    def num_timesteps(self, value: int) -> None:
        if self.model is not None:
            self.model.num_timesteps = int(value)
        else:
            self._num_timesteps = int(value)

    def _learn_kwargs(self) -> dict[str, Any]:
        """Extra arguments of SB3's ``learn`` (subclasses)."""
        return {}

    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False):
        """Train for ``total_timesteps`` more env steps (default: up to
        ``settings.total_timesteps`` in all, so a resumed run does the rest), with SB3's
        callbacks and progress bar; a checkpoint every ``checkpoint_freq`` steps and at the
        end when ``self.checkpoint`` is set. Returns self."""
        if self.model is None:
            raise RuntimeError(f"this {self.sb3_name} was loaded for inference "
                               f"({self.sb3_name}.load); it cannot train")
        from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback

        total = (self.settings.total_timesteps - self.num_timesteps if total_timesteps is None
                 else int(total_timesteps))  # an integer: that many more (SB3's meaning)
        if total <= 0:
            return self
        every = self.settings.checkpoint_freq if self.checkpoint is not None else 0
        given = callback if isinstance(callback, list) else [] if callback is None else [callback]
        callbacks = [c if isinstance(c, BaseCallback) else ConvertCallback(c) for c in given]
        self.model.set_logger(self.logger)
        self._learn_t0 = time.perf_counter()
        try:
            if self.settings.bc_episodes and "warm_start" not in self.results:
                total -= self._warm_start()
            self.model.learn(total, callback=CallbackList([*callbacks, _bookkeeping(self, every)]),
                             progress_bar=progress_bar, reset_num_timesteps=False,
                             **self._learn_kwargs())
        finally:
            self.wall_time_s += time.perf_counter() - self._learn_t0
            self._learn_t0 = None
        if every:
            self.save_checkpoint()
        return self

    def _warm_start(self) -> int:
        """The behaviour-cloning warm start (:mod:`gpslab.algos.sb3_warm_start`): the teacher's
        episodes through a training copy, the policy's mean action regressed on its actions;
        returns the env steps it took (added to SB3's count; ``results["warm_start"]``)."""
        from gpslab.algos import sb3_warm_start as ws

        s = self.settings
        data = ws.teacher_rollouts(self._make_env_copy(), s.bc_teacher, s.bc_episodes,
                                   self.seed)
        fit = ws.clone(self._mean_action, list(self.model.policy.parameters()), data.obs,
                       self._action_targets(data.actions), steps=s.bc_steps,
                       learning_rate=s.bc_learning_rate, seed=self.seed)
        self._keep_teacher_data(data)
        self.model.num_timesteps += data.steps
        self.results["warm_start"] = {"teacher": s.bc_teacher, "episodes": s.bc_episodes,
                                      "env_steps": int(data.steps), **fit}
        return int(data.steps)

    def _mean_action(self, obs):
        """The policy's mean action of a torch batch, differentiable (subclasses)."""
        raise NotImplementedError

    def _action_targets(self, actions: np.ndarray) -> np.ndarray:
        """The teacher's actions in the units :meth:`_mean_action` returns."""
        return actions

    def _keep_teacher_data(self, data) -> None:
        """Hook: SAC puts the teacher's transitions into its replay buffer."""

    # -- inference --------------------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True):
        """``(action, state)`` as SB3's ``predict``: batched or single observations; actions
        clipped to the action space."""
        obs = np.asarray(observation)
        want = self.policy.observation_space.shape
        if obs.shape != want and obs.shape[1:] != want:
            raise ValueError(f"observation must have shape {want} or (batch, *{want}), got "
                             f"{obs.shape}")
        return self.policy.predict(obs, state, episode_start, deterministic)

    # -- the contract gps-train uses ------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None):
        """The algorithm of a composed gps-train config: the ``algo`` node as settings, the
        experiment's ``conditions`` as the reset distribution
        (:func:`gpslab.algos.config.build_reset_options`), ``checkpoint.zip`` in ``run_dir``."""
        from gpslab.algos.config import algo_settings, build_reset_options, construct

        settings = algo_settings(cfg, cls)  # checked before the env is reset
        return construct(cls, env, settings, cfg, run_dir,
                         reset_options=build_reset_options(cfg, env))

    def progress(self) -> dict[str, Any]:
        """Env steps done of ``settings.total_timesteps``."""
        n = int(self.num_timesteps)
        return {"done": n, "total": int(self.settings.total_timesteps), "unit": self.progress_unit,
                "env_steps": n}

    def _rows_after_rollout(self) -> int:
        """The logger rows SB3 has dumped after a completed rollout (PPO: one per update)."""
        return int(self._updates)

    def _iterations(self) -> int:
        """The ``iterations`` of :meth:`summary` (PPO: updates)."""
        return int(self._updates)

    def summary(self) -> dict[str, Any]:
        """Env steps, the episode length, ``iterations`` and the mean return of the last
        training episodes (SB3's ``ep_info_buffer``; ``final_cost`` is minus it)."""
        out: dict[str, Any] = {"env_steps": int(self.num_timesteps), "horizon": self.horizon}
        if self.model is not None:
            rets = [float(e["r"]) for e in (self.model.ep_info_buffer or [])]
            mean = float(np.mean(rets)) if rets else None
            out.update(iterations=self._iterations(), train_return_mean=mean,
                       final_cost=None if mean is None else -mean)
        else:
            out.update(final_cost=self.results.get("final_cost"))
        return out

    # -- files: SB3's zip through the base's save/load (gpslab.algos.sb3_files) -----------------
    @classmethod
    def _format(cls) -> str:
        return f"gpslab-{cls.sb3_name.lower()}"

    def _extra_metadata(self) -> dict[str, Any]:
        return {**self.results, "final_cost": self.summary().get("final_cost")}

    def _get_arrays(self) -> dict[str, np.ndarray]:
        if self.model is None:
            raise RuntimeError(f"this {self.sb3_name} was loaded for inference "
                               f"({self.sb3_name}.load) and holds no SB3 training state to "
                               "save; copy the file instead")
        return {}  # the tensors are SB3's own zip members (policy.pth, the optimizers' .pth)

    def _write_file(self, path: str | os.PathLike, arrays: dict[str, np.ndarray],
                    meta: dict[str, Any]) -> Path:
        """SB3's zip plus ``gpslab.json`` (:func:`gpslab.algos.sb3_files.write_zip`); a
        checkpoint also gets the subclass's :meth:`_train_arrays` members."""
        if arrays:
            raise ValueError(f"{self.sb3_name}'s tensors are SB3's zip members; got arrays "
                             f"{sorted(arrays)}")
        extra = self._train_arrays() if self._training is not None else {}
        return sb3_files.write_zip(path, self.model, meta, fmt=self._format(), arrays=extra)

    @classmethod
    def _read_file(cls, path: str | os.PathLike) -> tuple[dict[str, Any], Any]:
        """The tensors and header of the zip (:func:`gpslab.algos.sb3_files.read_zip`)."""
        return sb3_files.read_zip(path, fmt=cls._format(), label=cls.sb3_name,
                                  train_members=cls.train_members,
                                  optional=cls.optional_members)

    def _build_policy(self, obs_space, act_space):
        """SB3's policy with the architecture of ``self.settings`` (subclasses)."""
        raise NotImplementedError

    def _set_arrays(self, arrays: dict[str, Any], metadata: dict[str, Any]) -> None:
        """The policy rebuilt from the header, its tensors checked and loaded; the saved
        results. ``ValueError`` for spaces that do not fit the env or tensors that do not fit
        the architecture (``load`` names the file)."""
        obs_space = sb3_files.space_from_meta(metadata.get("observation_space"),
                                              "observation_space")
        act_space = sb3_files.space_from_meta(metadata.get("action_space"), "action_space")
        if self.env is not None:
            sb3_files.check_spaces(self.env, obs_space, act_space)
        policy = self._build_policy(obs_space, act_space)
        state = {k: v for k, v in arrays.items() if not k.startswith("train.")}
        sb3_files.check_state_dict(state, policy.state_dict())
        policy.load_state_dict(state)
        policy.set_training_mode(False)
        self.policy = policy
        results = metadata.get("results") or {}
        self.results = {k: v for k, v in results.items() if k != "training"}

    # -- checkpoints: the JSON part of the base's contract ----------------------------------------
    def _train_arrays(self) -> dict[str, dict[str, np.ndarray]]:
        """``.npz`` members of a checkpoint (SAC: the replay buffer); none by default."""
        return {}

    def _extra_training(self) -> dict[str, Any]:
        """The subclass's part of the checkpoint's JSON ``training`` record."""
        return {}

    def _restore_extra(self, arrays: dict[str, Any], training: dict[str, Any]) -> None:
        """Put the subclass's checkpoint state back into the rebuilt ``self.model`` (optimizer
        states, buffers, counters); ``KeyError``/``TypeError``/``ValueError``/``RuntimeError``
        for what does not fit (reported naming the file)."""

    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """No ``train.`` arrays (the optimizer states are SB3's zip members) and the JSON
        record: rollouts, wall time, reset options and the subclass's part."""
        if self.model is None:
            raise RuntimeError(f"this {self.sb3_name} was loaded for inference "
                               f"({self.sb3_name}.load); it has no training state")
        running = time.perf_counter() - self._learn_t0 if self._learn_t0 is not None else 0.0
        return {}, {"updates": int(self._updates),
                    "wall_time_s": float(self.wall_time_s + running),
                    "reset_options": jsonable(self.reset_options), **self._extra_training()}

    def _restore_training_state(self, arrays: dict[str, Any], training: dict[str, Any],
                                where: str) -> None:
        """SB3's model rebuilt on the env, the checkpoint's weights loaded, the env-step and
        rollout counts and the reset options put back, then the subclass's state."""
        try:
            updates = int(training["updates"])
            wall = float(training["wall_time_s"])
            opts = training["reset_options"]
            opts = None if opts is None else _reset_options(opts)
            if updates < 0 or not np.isfinite(wall):
                raise ValueError("negative counts or non-finite values")
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: the training state of the checkpoint is malformed "
                                  f"({type(exc).__name__}: {exc})") from None
        steps = self._num_timesteps
        self.reset_options = opts
        self._setup_model()
        try:
            self.model.policy.load_state_dict({k: v for k, v in arrays.items()
                                               if not k.startswith("train.")})
            self.model.num_timesteps = steps
            self._updates = updates
            self._restore_extra(arrays, training)
            self._log_rows = self._rows_after_rollout()
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise PolicyFileError(f"{where}: {exc}") from None
        self.wall_time_s = wall


def _bookkeeping(algo: SB3Algorithm, every: int):
    """The SB3 callback :meth:`SB3Algorithm.learn` always adds: counts the rollouts (and the
    logger rows, :meth:`SB3Algorithm._rows_after_rollout`) and, with ``every`` > 0, writes the
    checkpoint before the first rollout that starts ``every`` or more env steps after the
    last one (between rollouts the weights hold every completed one, nothing half-done)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Bookkeeping(BaseCallback):
        def __init__(self):
            super().__init__()
            self.last = algo.num_timesteps

        def _on_rollout_start(self) -> None:
            if every and algo.num_timesteps - self.last >= every:
                self.last = algo.num_timesteps
                algo.save_checkpoint()

        def _on_rollout_end(self) -> None:
            algo._updates += 1
            algo._log_rows = algo._rows_after_rollout()

        def _on_step(self) -> bool:
            return True

    return _Bookkeeping()
