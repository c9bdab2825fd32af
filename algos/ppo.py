"""PPO (stable-baselines3) as gpslab's direct-policy-search baseline (thesis 4.3).

The thesis argues that direct policy search needs many more samples than guided policy search
and lands in poorer optima; this class lets ``gps-train ... algo=ppo`` measure that on the same
registered envs, with the same reset distribution as the GPS conditions and the same metric.
It is a thin wrapper: SB3's ``PPO`` trains (its loop, callbacks and progress bar); the common
:class:`gpslab.algos.base.BaseAlgorithm` gives the seed check, the env (a Gymnasium env or its
id), the logger, ``get_env``, save/load and checkpoint/resume; this class adds the reset
distribution, the update count and SB3's zip as its file (:mod:`gpslab.algos.ppo_files`).

Example::

    import gymnasium, gpslab
    from gpslab.algos import PPO

    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=180, max_torque=5.0,
                         cost="time_varying")
    starts = [{"state": [1.17 + 0.1 * i, 0.0]} for i in range(9)]   # the MDGPS conditions
    model = PPO(env, reset_options=starts, seed=0, total_timesteps=200_000).learn()
    path = model.save("ppo_pendulum")              # ppo_pendulum.zip
    model = PPO.load(path, env=env)                 # no code from the file runs
    action, _ = model.predict(env.reset()[0])

Seeds: ``seed`` seeds SB3 (torch, the env copies' resets and the choice of reset options), so
the same seed on the same machine gives the same run.

**The file.** ``save`` writes SB3's own zip (``stable_baselines3.PPO.load(path)`` works on it,
for users who trust the file) plus one member, ``gpslab.json``, with the metadata every gpslab
algorithm saves and the policy's spaces. :meth:`PPO.load` never reads SB3's pickled ``data``:
it rebuilds SB3's ``ActorCriticPolicy`` from ``gpslab.json`` and loads ``policy.pth`` with
``torch.load(weights_only=True)``, checking every tensor's name, dtype and shape. A zip
without ``gpslab.json`` (e.g. one SB3 or rl-zoo wrote) is refused with a message saying so.

**Checkpoints.** ``checkpoint.zip`` is the same zip with ``results.training`` (the update
count, the reward normaliser, the reset options, the wall time); its ``policy.optimizer.pth``
holds Adam's state. :meth:`BaseAlgorithm.resume` continues from it up to
``settings.total_timesteps``. The env copies start new episodes (one cut by a kill is not
continued) and the random streams restart from the seed, so a resumed run is not bit-identical
to an uninterrupted one (PPO is stochastic anyway); nothing completed is lost.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from gpslab.algos import ppo_files
from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.files import jsonable
from gpslab.algos.ppo_files import META_NAME
from gpslab.algos.ppo_settings import PPOSettings
from gpslab.serialization import PolicyFileError
from gpslab.validation import resolve_horizon

__all__ = ["META_NAME", "PPO", "ConditionResets"]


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


class PPO(BaseAlgorithm, name="ppo"):
    """stable-baselines3 PPO on a gpslab (or any Gymnasium) env, SB3-style.

    Parameters
    ----------
    env : gymnasium.Env or str
        The env (or its id, made with ``env_kwargs``); ``n_envs`` copies are made from its spec
        for training. ``None`` only when loading.
    settings : PPOSettings, optional
        The options (defaults: :class:`gpslab.algos.ppo_settings.PPOSettings`); keyword
        ``overrides`` replace single options (``PPO(env, total_timesteps=10_000)``).
    reset_options : list of dict, optional
        Reset distribution: each training episode starts from one of these (uniformly), as the
        GPS conditions; None: the env's own reset.
    seed : int, optional
        Seeds SB3 (torch, env resets, the reset draw): same seed, same run.
    verbose : int
        0 silent, 1 the logger prints each dump (one per update).
    log_dir, tensorboard_log : path, optional
        Folder of the CSV/TensorBoard logs (``progress.csv``: one row per update).
    checkpoint : path, optional
        Where :meth:`learn` writes the training checkpoint, every ``checkpoint_freq`` env steps
        and at the end (default ``log_dir / "checkpoint.zip"``; none without either).

    Attributes
    ----------
    model : stable_baselines3.PPO or None (None for a policy loaded by :meth:`load`),
    policy : SB3's ``ActorCriticPolicy`` (what :meth:`predict` runs),
    horizon : int or None, the episode length of the training copies (None: the env has none),
    num_timesteps : env steps of training, counted by SB3 where the vectorised env is stepped,
    results : dict, what the run's reports keep in the file (e.g. ``learning_curve``),
    wall_time_s : float, seconds spent in :meth:`learn`.
    """

    settings_class = PPOSettings
    checkpoint_file = "checkpoint.zip"
    progress_unit = "env_steps"
    simulator_optional = True  # PPO only steps the env: any Gymnasium env with Box spaces
    needs_state_differences = False

    def __init__(self, env: Any, settings: PPOSettings | None = None, *,
                 reset_options: list[dict[str, Any]] | None = None, seed: int | None = None,
                 verbose: int = 0, log_dir: str | os.PathLike | None = None,
                 tensorboard_log: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, env_kwargs: dict | None = None,
                 _init_setup_model: bool = True, **overrides: Any):
        settings = PPOSettings() if settings is None else settings
        if not isinstance(settings, PPOSettings):
            raise TypeError(f"settings must be a PPOSettings, got {type(settings).__name__}")
        self.settings = settings.replace(**overrides) if overrides else settings
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        if env is not None and getattr(self.env, "spec", None) is None:
            raise ValueError(f"PPO needs an env made by gymnasium.make (its spec makes the "
                             f"training copies), got {type(env).__name__}")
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
        self.results: dict[str, Any] = {}
        self.wall_time_s = 0.0
        self._updates = 0  # completed updates (one per rollout of n_steps x n_envs steps)
        self._learn_t0: float | None = None
        self.model = self.policy = None
        if _init_setup_model:
            self._setup_model()

    # -- training ---------------------------------------------------------------------------------
    def _make_env_copy(self):
        env = gymnasium.make(self.env.spec.id, **self._copy_kwargs)
        return ConditionResets(env, self.reset_options) if self.reset_options else env

    def _setup_model(self) -> None:
        """SB3's PPO on ``n_envs`` seeded copies of the env (``self.model``); its vectorised
        env is what :meth:`get_env` returns."""
        if self.env is None:
            raise ValueError("PPO needs the training env: pass env=")
        from stable_baselines3 import PPO as SB3PPO
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        s = self.settings
        vec = make_vec_env(self._make_env_copy, n_envs=s.n_envs, seed=self.seed)
        if s.normalize_reward:
            vec = VecNormalize(vec, norm_obs=False, norm_reward=True, gamma=s.gamma)
        self.model = SB3PPO("MlpPolicy", vec, n_steps=s.n_steps, batch_size=s.batch_size,
                            n_epochs=s.n_epochs, gamma=s.gamma, gae_lambda=s.gae_lambda,
                            learning_rate=s.learning_rate, clip_range=s.clip_range,
                            ent_coef=s.ent_coef, vf_coef=s.vf_coef,
                            max_grad_norm=s.max_grad_norm, use_sde=s.use_sde,
                            sde_sample_freq=s.sde_sample_freq,
                            policy_kwargs=ppo_files.policy_kwargs(s), seed=self.seed,
                            device="cpu", verbose=0)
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

    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False) -> PPO:
        """Train for ``total_timesteps`` more env steps (default: up to
        ``settings.total_timesteps`` in all, so a resumed run does the rest), with SB3's
        callbacks and progress bar; a checkpoint every ``checkpoint_freq`` steps and at the
        end when ``self.checkpoint`` is set. Returns self."""
        if self.model is None:
            raise RuntimeError("this PPO was loaded for inference (PPO.load); it cannot train")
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
            self.model.learn(total, callback=CallbackList([*callbacks, _bookkeeping(self, every)]),
                             progress_bar=progress_bar, reset_num_timesteps=False)
        finally:
            self.wall_time_s += time.perf_counter() - self._learn_t0
            self._learn_t0 = None
        if every:
            self.save_checkpoint()
        return self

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
        """PPO of a composed gps-train config: the ``algo`` node as settings, the experiment's
        ``conditions`` as the reset distribution (:func:`gpslab.algos.config.build_reset_options`),
        ``checkpoint.zip`` in ``run_dir``."""
        from gpslab.algos.config import algo_settings, build_reset_options, construct

        settings = algo_settings(cfg, cls)  # checked before the env is reset
        return construct(cls, env, settings, cfg, run_dir,
                         reset_options=build_reset_options(cfg, env))

    def progress(self) -> dict[str, Any]:
        """Env steps done of ``settings.total_timesteps``."""
        n = int(self.num_timesteps)
        return {"done": n, "total": int(self.settings.total_timesteps), "unit": self.progress_unit,
                "env_steps": n}

    def summary(self) -> dict[str, Any]:
        """Env steps, the episode length, updates (``iterations``) and the mean return of the
        last training episodes (SB3's ``ep_info_buffer``; ``final_cost`` is minus it)."""
        out: dict[str, Any] = {"env_steps": int(self.num_timesteps), "horizon": self.horizon}
        if self.model is not None:
            rets = [float(e["r"]) for e in (self.model.ep_info_buffer or [])]
            mean = float(np.mean(rets)) if rets else None
            out.update(iterations=int(self._updates), train_return_mean=mean,
                       final_cost=None if mean is None else -mean)
        else:
            out.update(final_cost=self.results.get("final_cost"))
        return out

    # -- files: SB3's zip through the base's save/load (gpslab.algos.ppo_files) -----------------
    def _extra_metadata(self) -> dict[str, Any]:
        return {**self.results, "final_cost": self.summary().get("final_cost")}

    def _get_arrays(self) -> dict[str, np.ndarray]:
        if self.model is None:
            raise RuntimeError("this PPO was loaded for inference (PPO.load) and holds no SB3 "
                               "training state to save; copy the file instead")
        return {}  # the tensors are SB3's own zip members (policy.pth, policy.optimizer.pth)

    def _write_file(self, path: str | os.PathLike, arrays: dict[str, np.ndarray],
                    meta: dict[str, Any]) -> Path:
        """SB3's zip plus ``gpslab.json`` (:func:`gpslab.algos.ppo_files.write_zip`)."""
        if arrays:
            raise ValueError(f"PPO's tensors are SB3's zip members; got arrays {sorted(arrays)}")
        return ppo_files.write_zip(path, self.model, meta)

    @classmethod
    def _read_file(cls, path: str | os.PathLike) -> tuple[dict[str, Any], Any]:
        """The tensors and header of a PPO zip (:func:`gpslab.algos.ppo_files.read_zip`)."""
        return ppo_files.read_zip(path)

    def _set_arrays(self, arrays: dict[str, Any], metadata: dict[str, Any]) -> None:
        """The policy rebuilt from the header, its tensors checked and loaded; the saved
        results. ``ValueError`` for spaces that do not fit the env or tensors that do not fit
        the architecture (``load`` names the file)."""
        obs_space = ppo_files.space_from_meta(metadata.get("observation_space"),
                                              "observation_space")
        act_space = ppo_files.space_from_meta(metadata.get("action_space"), "action_space")
        if self.env is not None:
            ppo_files.check_spaces(self.env, obs_space, act_space)
        policy = ppo_files.build_policy(self.settings, obs_space, act_space)
        state = {k: v for k, v in arrays.items() if k != ppo_files.OPTIMIZER_KEY}
        ppo_files.check_state_dict(state, policy.state_dict())
        policy.load_state_dict(state)
        policy.set_training_mode(False)
        self.policy = policy
        results = metadata.get("results") or {}
        self.results = {k: v for k, v in results.items() if k != "training"}

    # -- checkpoints: the JSON part of the base's contract ----------------------------------------
    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """No ``train.`` arrays (Adam's state is the zip's ``policy.optimizer.pth``) and the
        JSON record: updates (= progress rows), wall time, reset options, the reward normaliser's
        running statistics."""
        if self.model is None:
            raise RuntimeError("this PPO was loaded for inference (PPO.load); it has no "
                               "training state")
        running = time.perf_counter() - self._learn_t0 if self._learn_t0 is not None else 0.0
        rms = getattr(self.model.get_env(), "ret_rms", None)
        return {}, {
            "updates": int(self._updates), "wall_time_s": float(self.wall_time_s + running),
            "reset_options": jsonable(self.reset_options),
            "ret_rms": None if rms is None else {"mean": float(np.asarray(rms.mean)),
                                                 "var": float(np.asarray(rms.var)),
                                                 "count": float(rms.count)}}

    def _restore_training_state(self, arrays: dict[str, Any], training: dict[str, Any],
                                where: str) -> None:
        """SB3's model rebuilt on the env, the checkpoint's weights and Adam state loaded, the
        env-step and update counts, the reward normaliser and the reset options put back."""
        try:
            updates = int(training["updates"])
            wall = float(training["wall_time_s"])
            opts = training["reset_options"]
            opts = None if opts is None else _reset_options(opts)
            rms = training["ret_rms"]
            rms = None if rms is None else {k: float(rms[k]) for k in ("mean", "var", "count")}
            if updates < 0 or not np.isfinite(wall) or (
                    rms is not None and not all(np.isfinite(list(rms.values())))):
                raise ValueError("negative counts or non-finite values")
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: the training state of the checkpoint is malformed "
                                  f"({type(exc).__name__}: {exc})") from None
        steps = self._num_timesteps
        self.reset_options = opts
        self._setup_model()
        policy = self.model.policy
        try:
            ppo_files.check_optimizer_state(arrays[ppo_files.OPTIMIZER_KEY],
                                            list(policy.parameters()))
            policy.load_state_dict({k: v for k, v in arrays.items()
                                    if k != ppo_files.OPTIMIZER_KEY})
            policy.optimizer.load_state_dict(arrays[ppo_files.OPTIMIZER_KEY])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise PolicyFileError(f"{where}: {exc}") from None
        self.model.num_timesteps = steps
        # SB3 logs train/n_updates from its counter (one per epoch; no public setter)
        self.model._n_updates = updates * self.settings.n_epochs
        vec = self.model.get_env()
        if rms is not None and hasattr(vec, "ret_rms"):
            vec.ret_rms.mean, vec.ret_rms.var = np.float64(rms["mean"]), np.float64(rms["var"])
            vec.ret_rms.count = rms["count"]
        self._updates = self._log_rows = updates  # SB3 dumps one progress row per update
        self.wall_time_s = wall


def _bookkeeping(ppo: PPO, every: int):
    """The SB3 callback :meth:`PPO.learn` always adds: counts the updates (and the logger rows:
    SB3 dumps one per update) and, with ``every`` > 0, writes the checkpoint after the update
    that completes ``every`` more env steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Bookkeeping(BaseCallback):
        def __init__(self):
            super().__init__()
            self.last = ppo.num_timesteps

        def _on_rollout_start(self) -> None:
            # between updates: the weights hold every completed rollout, nothing half-done
            if every and ppo.num_timesteps - self.last >= every:
                self.last = ppo.num_timesteps
                ppo.save_checkpoint()

        def _on_rollout_end(self) -> None:
            # a whole rollout: SB3 dumps its log row and trains on it next
            ppo._updates += 1
            ppo._log_rows = ppo._updates

        def _on_step(self) -> bool:
            return True

    return _Bookkeeping()
