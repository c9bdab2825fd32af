"""PPO (stable-baselines3) as gpslab's direct-policy-search baseline (thesis 4.3).

The thesis argues that direct policy search needs many more samples than guided policy search
and lands in poorer optima; this class lets ``gps-train ... algo=ppo`` measure that on the same
registered envs, with the same reset distribution as the GPS conditions and the same metric.
It is a thin wrapper: SB3's ``PPO`` trains (its logger, callbacks and progress bar), this
class adds the reset distribution, gpslab's settings record, checkpoints and a loader that
never unpickles.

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
for users who trust the file) plus one more member, ``gpslab.json``: format name and version,
the settings, the env id and kwargs, the observation and action spaces (shape, dtype, bounds)
and the results. SB3's loader unpickles the zip's ``data`` member (cloudpickle: spaces,
schedules, classes), so a crafted zip runs code in ``PPO.load`` of SB3. gpslab's
:meth:`PPO.load` never reads ``data``: it rebuilds SB3's ``ActorCriticPolicy`` from
``gpslab.json`` and loads ``policy.pth`` with ``torch.load(weights_only=True)`` (tensors only),
checking every tensor's name, dtype and shape against the rebuilt policy. A zip without
``gpslab.json`` (e.g. one SB3 or rl-zoo wrote) is refused with a message saying so.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from gpslab.algos.ppo_settings import ACTIVATIONS, PPOSettings
from gpslab.serialization import PolicyFileError, atomic_write

__all__ = ["META_NAME", "PPO", "ConditionResets"]

#: the member of the zip that gpslab reads (JSON), and its format name / version
META_NAME = "gpslab.json"
FORMAT = "gpslab-ppo"
FORMAT_VERSION = 1


class ConditionResets(gymnasium.Wrapper):
    """Resets to one of ``options`` (a list of ``reset`` options, e.g. ``{"state": x0}`` or
    SUPERball's ``{"face": 2}``), drawn uniformly: the reset distribution of the GPS conditions.

    The draw is seeded by the first ``reset(seed=...)`` (SB3 seeds each env copy); an explicit
    ``options`` argument to ``reset`` wins over the draw (evaluation from given starts).
    """

    def __init__(self, env: gymnasium.Env, options: list[dict[str, Any]]):
        super().__init__(env)
        if not options or not all(isinstance(o, dict) for o in options):
            raise ValueError(f"reset_options must be a non-empty list of dicts, got {options!r}")
        self.reset_options = [dict(o) for o in options]
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options is None:
            options = self.reset_options[int(self._rng.integers(len(self.reset_options)))]
        return self.env.reset(seed=seed, options=options)


def _space_meta(space) -> dict[str, Any]:
    if not isinstance(space, gymnasium.spaces.Box):
        raise TypeError(f"PPO here supports Box spaces, got {type(space).__name__}")
    return {"shape": list(space.shape), "dtype": str(space.dtype),
            "low": np.asarray(space.low, dtype=float).ravel().tolist(),
            "high": np.asarray(space.high, dtype=float).ravel().tolist()}


def _space_from_meta(meta: Any, what: str, where: str):
    try:
        shape = tuple(int(s) for s in meta["shape"])
        dtype = np.dtype(str(meta["dtype"]))
        # JSON has no inf: unbounded coordinates are saved as null
        low = np.array([-np.inf if v is None else v for v in meta["low"]], dtype=float).reshape(shape)
        high = np.array([np.inf if v is None else v for v in meta["high"]], dtype=float).reshape(shape)
        if dtype.kind != "f":
            raise ValueError(f"dtype {dtype} is not a float type")
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyFileError(f"{where}: {what} in {META_NAME} is malformed ({exc})") from None
    return gymnasium.spaces.Box(low.astype(dtype), high.astype(dtype), shape, dtype=dtype)


def _finite_or_none(values: list[float]) -> list[float | None]:
    return [v if np.isfinite(v) else None for v in values]


def _build_policy(settings: PPOSettings, obs_space, act_space):
    """SB3's ``ActorCriticPolicy`` with the architecture ``settings`` names (CPU)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    return ActorCriticPolicy(obs_space, act_space, lambda _: 0.0, use_sde=bool(settings.use_sde),
                             **_policy_kwargs(settings)).to(torch.device("cpu"))


def _policy_kwargs(s: PPOSettings) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` of the architecture (``use_sde`` is SB3's own argument)."""
    import torch

    return {"net_arch": {"pi": list(s.net_arch), "vf": list(s.net_arch)},
            "activation_fn": getattr(torch.nn, ACTIVATIONS[s.activation]),
            "log_std_init": float(s.log_std_init)}


def _check_spaces(env, obs_space, act_space, where: str) -> None:
    """``PolicyFileError`` unless ``env``'s spaces have the saved shapes."""
    for name, saved, given in (("observation", obs_space, env.observation_space),
                               ("action", act_space, env.action_space)):
        if getattr(given, "shape", None) != saved.shape:
            raise PolicyFileError(f"{where}: the policy's {name} space has shape {saved.shape}, "
                                  f"the env's {getattr(given, 'shape', None)}")


class PPO:
    """stable-baselines3 PPO on a gpslab (or any Gymnasium) env, SB3-style.

    Parameters
    ----------
    env : gymnasium.Env or str
        The env (or its id); ``n_envs`` copies are made from its spec for training.
    settings : PPOSettings, optional
        The options (defaults: :class:`gpslab.algos.ppo_settings.PPOSettings`); keyword
        ``overrides`` replace single options (``PPO(env, total_timesteps=10_000)``).
    reset_options : list of dict, optional
        Reset distribution: each training episode starts from one of these (uniformly), as the
        GPS conditions; None: the env's own reset.
    seed : int, optional
        Seeds SB3 (torch, env resets, the reset draw): same seed, same run.
    verbose : int
        0 silent, 1 SB3's logger prints each dump.
    log_dir : path, optional
        Folder of SB3's CSV/TensorBoard logs and of the checkpoints (``checkpoint.zip``).

    Attributes
    ----------
    model : stable_baselines3.PPO or None (None for a policy loaded by :meth:`load`),
    policy : SB3's ``ActorCriticPolicy`` (what :meth:`predict` runs),
    num_timesteps : env steps of training, counted by SB3 where the vectorised env is stepped.
    """

    settings_class = PPOSettings

    def __init__(self, env: Any, settings: PPOSettings | None = None, *,
                 reset_options: list[dict[str, Any]] | None = None, seed: int | None = None,
                 verbose: int = 0, log_dir: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, _keep_log_rows: int | None = None,
                 **overrides: Any):
        settings = settings or PPOSettings()
        self.settings = settings.replace(**overrides) if overrides else settings
        if seed is not None and (isinstance(seed, bool) or not float(seed).is_integer()):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self.verbose = int(verbose)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.checkpoint_path = (Path(checkpoint) if checkpoint is not None else
                                (self.log_dir / "checkpoint.zip" if self.log_dir else None))
        self.reset_options = None if reset_options is None else [dict(o) for o in reset_options]
        if isinstance(env, str):
            import gpslab  # noqa: F401  (registers the gpslab/ ids)

            env = gymnasium.make(env)
        if getattr(env, "spec", None) is None:
            raise ValueError("PPO needs an env made by gymnasium.make (its spec makes the "
                             "training copies)")
        self.env = env
        self.env_id = env.spec.id
        self.env_kwargs = dict(env.spec.kwargs or {})
        if self.settings.horizon is not None and "horizon" in self.env_kwargs:
            self.env_kwargs["horizon"] = self.settings.horizon
        if self.reset_options is not None:
            ConditionResets(env, self.reset_options)  # validates them now, not in the first reset
        self.results: dict[str, Any] = {}
        self.wall_time_s = 0.0
        self._keep_log_rows = _keep_log_rows  # a resumed run appends to progress.csv
        self.model = self._make_model()
        self.policy = self.model.policy

    # -- training ---------------------------------------------------------------------------------
    def _make_env_copy(self):
        env = gymnasium.make(self.env_id, **self.env_kwargs)
        return ConditionResets(env, self.reset_options) if self.reset_options else env

    def _make_model(self):
        from stable_baselines3 import PPO as SB3PPO
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        s = self.settings
        vec = make_vec_env(self._make_env_copy, n_envs=s.n_envs, seed=self.seed)
        if s.normalize_reward:
            vec = VecNormalize(vec, norm_obs=False, norm_reward=True, gamma=s.gamma)
        model = SB3PPO("MlpPolicy", vec, n_steps=s.n_steps, batch_size=s.batch_size,
                       n_epochs=s.n_epochs, gamma=s.gamma, gae_lambda=s.gae_lambda,
                       learning_rate=s.learning_rate, clip_range=s.clip_range,
                       ent_coef=s.ent_coef, vf_coef=s.vf_coef, max_grad_norm=s.max_grad_norm,
                       use_sde=s.use_sde, sde_sample_freq=s.sde_sample_freq,
                       policy_kwargs=_policy_kwargs(s), seed=self.seed, device="cpu", verbose=0)
        if self.log_dir is not None or self.verbose:
            from gpslab.logger import make_logger

            model.set_logger(make_logger(self.log_dir, verbose=self.verbose,
                                         keep_rows=self._keep_log_rows))
        return model

    @property
    def num_timesteps(self) -> int:
        """Env steps of training so far (SB3's count, where the vectorised env is stepped)."""
        return int(self.model.num_timesteps) if self.model is not None else int(
            self.results.get("num_timesteps", 0))

    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False) -> PPO:
        """Train for ``total_timesteps`` more env steps (default: up to
        ``settings.total_timesteps`` in all), with SB3's callbacks and progress bar; a
        checkpoint every ``checkpoint_freq`` steps and at the end (``checkpoint.zip`` in
        ``log_dir``; :meth:`resume` continues from it). Returns self."""
        if self.model is None:
            raise RuntimeError("this PPO was loaded for inference (PPO.load); it cannot train")
        from stable_baselines3.common.callbacks import CallbackList

        # None: up to settings.total_timesteps in all (a resumed run does the rest); an integer:
        # that many more steps (SB3's meaning with reset_num_timesteps=False)
        total = (self.settings.total_timesteps - self.num_timesteps if total_timesteps is None
                 else int(total_timesteps))
        if total <= 0:
            return self
        callbacks = [] if callback is None else (list(callback) if isinstance(callback, list)
                                                 else [callback])
        if self.checkpoint_path is not None and self.settings.checkpoint_freq:
            callbacks.append(_Checkpoints(self, self.settings.checkpoint_freq))
        t0 = time.perf_counter()
        self.model.learn(total, callback=CallbackList(callbacks) if callbacks else None,
                         progress_bar=progress_bar, reset_num_timesteps=False)
        self.wall_time_s += time.perf_counter() - t0
        if self.checkpoint_path is not None and self.settings.checkpoint_freq:
            self.save(self.checkpoint_path)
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
    def summary(self) -> dict[str, Any]:
        """Env steps, wall time, updates and the mean training-episode return of the last
        episodes (SB3's ``ep_info_buffer``; ``final_cost`` is minus it)."""
        out: dict[str, Any] = {"env_steps": self.num_timesteps, "horizon": self.settings.horizon}
        if self.model is not None:
            rets = [float(e["r"]) for e in self.model.ep_info_buffer]
            mean = float(np.mean(rets)) if rets else None
            out.update(iterations=int(self.model._n_updates // max(self.settings.n_epochs, 1)),
                       train_return_mean=mean, final_cost=None if mean is None else -mean)
        else:
            out.update(final_cost=self.results.get("final_cost"))
        return out

    def plot_data(self) -> dict[str, Any]:
        """Nothing to plot from the optimiser itself (the reports plot the policy's rollouts)."""
        return {}

    # -- files ------------------------------------------------------------------------------------
    def _metadata(self) -> dict[str, Any]:
        space = self.policy
        obs, act = _space_meta(space.observation_space), _space_meta(space.action_space)
        for m in (obs, act):
            m["low"], m["high"] = _finite_or_none(m["low"]), _finite_or_none(m["high"])
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "class": "PPO",
                "settings": self.settings.to_dict(), "env_id": self.env_id,
                "env_kwargs": _env_kwargs_json(self.env_kwargs), "seed": self.seed,
                "observation_space": obs, "action_space": act,
                "num_timesteps": self.num_timesteps,
                "results": {**self.results, "final_cost": self.summary().get("final_cost")},
                "train": self._training_state()}

    def _training_state(self) -> dict[str, Any]:
        """What :meth:`resume` needs besides the zip's tensors (weights and Adam's moments):
        SB3's update count, the reward normaliser's running statistics, the reset options,
        the wall time so far (JSON; no pickle)."""
        if self.model is None:
            return {}
        out: dict[str, Any] = {"n_updates": int(self.model._n_updates),
                               "wall_time_s": float(self.wall_time_s),
                               "reset_options": _env_kwargs_json({"o": self.reset_options})}
        vec = self.model.get_env()
        rms = getattr(vec, "ret_rms", None)
        if rms is not None:
            out["ret_rms"] = {"mean": float(np.asarray(rms.mean)), "var": float(np.asarray(rms.var)),
                              "count": float(rms.count)}
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write SB3's zip plus ``gpslab.json`` (see the module docstring), atomically: a
        temporary file in the same folder, fsynced, then renamed over ``path``. Returns the
        path (suffix ``.zip``)."""
        if self.model is None:
            raise RuntimeError("this PPO was loaded for inference (PPO.load) and holds no SB3 "
                               "training state to save; copy the file instead")
        path = Path(path)
        path = path.with_suffix(".zip") if path.suffix != ".zip" else path
        with atomic_write(path, suffix=".tmp.zip") as tmp:
            self.model.save(tmp)
            with zipfile.ZipFile(tmp, "a") as zf:
                zf.writestr(META_NAME, json.dumps(self._metadata(), indent=1, allow_nan=False))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None) -> PPO:
        """A policy saved by :meth:`save`, for ``predict`` (no training state); no code from
        the file is executed. ``env`` (optional) is checked against the saved spaces.

        Raises :class:`gpslab.serialization.PolicyFileError` (a ``ValueError``) for a missing
        file, one that is not a zip, a zip without ``gpslab.json`` (SB3's own zips: their
        ``data`` member would have to be unpickled), malformed metadata, a ``policy.pth`` that
        is not a plain tensor file, or tensors whose names, dtypes or shapes differ from the
        policy the metadata describes.
        """
        import torch

        p, where = Path(path), repr(str(path))
        if not p.is_file():
            raise PolicyFileError(f"policy file {where} does not exist")
        if not zipfile.is_zipfile(p):
            raise PolicyFileError(f"{where} is not a zip file: PPO policies are the zips "
                                  "gpslab's PPO.save writes")
        try:
            with zipfile.ZipFile(p) as zf:
                names = set(zf.namelist())
                if META_NAME not in names:
                    raise PolicyFileError(
                        f"{where} has no {META_NAME}: not written by gpslab's PPO. gpslab does "
                        "not read SB3's 'data' member (it is unpickled by SB3's loader and can "
                        "run code); load it with stable_baselines3.PPO.load only if you trust "
                        "its source")
                if "policy.pth" not in names:
                    raise PolicyFileError(f"{where} has no policy.pth")
                raw_meta, raw_policy = zf.read(META_NAME), zf.read("policy.pth")
        except (zipfile.BadZipFile, OSError) as exc:
            raise PolicyFileError(f"{where} is a corrupt zip file ({exc})") from None
        try:
            meta = json.loads(raw_meta)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PolicyFileError(f"{where}: {META_NAME} is not valid JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise PolicyFileError(f"{where}: {META_NAME} is not a gpslab PPO header")
        version = meta.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise PolicyFileError(f"{where} uses format version {version!r}; this gpslab reads "
                                  f"up to {FORMAT_VERSION}")
        try:
            settings = PPOSettings.from_dict(meta.get("settings") or {})
        except (TypeError, ValueError) as exc:
            raise PolicyFileError(f"{where}: bad settings in {META_NAME} ({exc})") from None
        obs_space = _space_from_meta(meta.get("observation_space"), "observation_space", where)
        act_space = _space_from_meta(meta.get("action_space"), "action_space", where)
        if env is not None:
            _check_spaces(env, obs_space, act_space, where)
        try:
            state = torch.load(io.BytesIO(raw_policy), map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 (torch raises UnpicklingError, RuntimeError, ...)
            raise PolicyFileError(f"{where}: policy.pth is not a plain tensor file, refused "
                                  f"without running it ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        policy = _build_policy(settings, obs_space, act_space)
        _check_state_dict(state, policy.state_dict(), where)
        policy.load_state_dict(state)
        policy.set_training_mode(False)
        self = cls.__new__(cls)
        self.settings, self.seed, self.verbose = settings, meta.get("seed"), 0
        self.log_dir = self.checkpoint_path = None
        self.reset_options, self.env = None, env
        self.env_id, self.env_kwargs = meta.get("env_id"), dict(meta.get("env_kwargs") or {})
        self.results = dict(meta.get("results") or {})
        self.results["num_timesteps"] = int(meta.get("num_timesteps") or 0)
        if isinstance(meta.get("train"), dict):
            self.results["_meta_train"] = meta["train"]
        self.wall_time_s = 0.0
        self.model, self.policy = None, policy
        return self


    @classmethod
    def resume(cls, path: str | os.PathLike, env: Any, *, verbose: int = 0,
               log_dir: str | os.PathLike | None = None) -> PPO:
        """Continue a run from its checkpoint (``checkpoint.zip``, written by :meth:`save`
        during :meth:`learn`): the weights and Adam's state (``torch.load(weights_only=True)``),
        the env-step and update counts, the reward normaliser, the reset options, the wall time
        and the results so far (e.g. the learning curve); ``learn()`` then trains up to
        ``settings.total_timesteps``. The env copies start new episodes (one cut by a kill is
        not continued) and the random streams restart from the seed, so a resumed run is not
        bit-identical to an uninterrupted one (PPO is stochastic anyway); nothing completed is
        lost. Every check of :meth:`load` applies."""
        from stable_baselines3.common.running_mean_std import RunningMeanStd

        loaded = cls.load(path, env=env)
        meta = loaded.results.pop("_meta_train", None) or {}
        opts = (meta.get("reset_options") or {}).get("o")
        n_updates = int(meta.get("n_updates", 0))
        new = cls(env, loaded.settings, reset_options=opts, seed=loaded.seed, verbose=verbose,
                  log_dir=log_dir, checkpoint=path,
                  _keep_log_rows=n_updates // loaded.settings.n_epochs)  # one row per update
        new.model.set_parameters(str(path), exact_match=True, device="cpu")  # tensors only
        new.model.num_timesteps = int(loaded.results.pop("num_timesteps", 0))
        new.model._n_updates = n_updates
        new.wall_time_s = float(meta.get("wall_time_s", 0.0))
        rms, vec = meta.get("ret_rms"), new.model.get_env()
        if rms is not None and hasattr(vec, "ret_rms"):
            r = RunningMeanStd(shape=())
            r.mean, r.var, r.count = np.float64(rms["mean"]), np.float64(rms["var"]), rms["count"]
            vec.ret_rms = r
        new.results = loaded.results
        return new


def _env_kwargs_json(kwargs: dict) -> dict | None:
    """The env kwargs as JSON, or None when they hold something JSON cannot (the env then
    cannot be re-made from the file)."""
    from gpslab.algos.base import _jsonable

    try:
        return _jsonable(dict(kwargs))
    except TypeError:
        return None


def _check_state_dict(state: Any, expected: dict, where: str) -> None:
    """``PolicyFileError`` naming the first tensor whose name, dtype or shape is not what the
    policy the metadata describes has."""
    import torch

    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PolicyFileError(f"{where}: policy.pth does not hold a dict of tensors")
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise PolicyFileError(f"{where}: policy.pth tensors do not fit the saved architecture "
                              f"(missing {missing}, unexpected {extra})")
    for name, want in expected.items():
        got = state[name]
        if got.dtype != want.dtype or tuple(got.shape) != tuple(want.shape):
            raise PolicyFileError(f"{where}: tensor {name!r} is {got.dtype} {tuple(got.shape)}, "
                                  f"expected {want.dtype} {tuple(want.shape)}")
        if not bool(torch.isfinite(got).all()):
            raise PolicyFileError(f"{where}: tensor {name!r} holds NaN or inf")


class _Checkpoints:
    """SB3 callback factory: ``PPO.save(checkpoint_path)`` after the update that completes
    ``every`` more env steps (SB3 calls ``on_rollout_start`` after each update)."""

    def __new__(cls, ppo: PPO, every: int):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Save(BaseCallback):
            def __init__(self):
                super().__init__()
                self.last = ppo.num_timesteps

            def _on_rollout_start(self) -> None:
                # between updates: the weights hold every completed rollout, nothing half-done
                if self.num_timesteps - self.last >= every:
                    self.last = self.num_timesteps
                    ppo.save(ppo.checkpoint_path)

            def _on_step(self) -> bool:
                return True

        return _Save()
