"""PPO (stable-baselines3) as gpslab's direct-policy-search baseline (thesis 4.3).

The thesis argues that direct policy search needs many more samples than guided policy search
and lands in poorer optima; this class lets ``gps-train ... algo=ppo`` measure that on the same
registered envs, with the same reset distribution as the GPS conditions and the same metric.
It is a thin wrapper: SB3's ``PPO`` trains (its loop, callbacks and progress bar); the common
:class:`gpslab.algos.sb3_base.SB3Algorithm` gives the reset distribution, the training copies,
``learn``/``predict``, SB3's zip as the file (:mod:`gpslab.algos.sb3_files`) and
checkpoint/resume; this class adds PPO's model, its policy and what its checkpoint holds (Adam's
state, the reward normaliser, the update count).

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

from typing import Any

import numpy as np

from gpslab.algos import sb3_files
from gpslab.algos.ppo_settings import ACTIVATIONS, PPOSettings
from gpslab.algos.sb3_base import ConditionResets, SB3Algorithm
from gpslab.algos.sb3_files import META_NAME

__all__ = ["META_NAME", "PPO", "ConditionResets", "policy_kwargs"]


def policy_kwargs(s: PPOSettings) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` of the architecture of settings ``s`` (``use_sde`` is SB3's
    own argument)."""
    import torch

    return {"net_arch": {"pi": list(s.net_arch), "vf": list(s.net_arch)},
            "activation_fn": getattr(torch.nn, ACTIVATIONS[s.activation]),
            "log_std_init": float(s.log_std_init)}


class PPO(SB3Algorithm, name="ppo"):
    """stable-baselines3 PPO on a gpslab (or any Gymnasium) env, SB3-style.

    Parameters and attributes: :class:`gpslab.algos.sb3_base.SB3Algorithm`; ``settings`` is a
    :class:`PPOSettings` (``PPO(env, total_timesteps=10_000)`` overrides single options).
    ``iterations`` in :meth:`summary` counts PPO updates (one per rollout of
    ``n_steps x n_envs`` env steps).
    """

    settings_class = PPOSettings
    sb3_name = "PPO"
    train_members = {"policy.optimizer.pth": sb3_files.OPTIMIZER_KEY}

    def _wrap_vec(self, vec):
        if not self.settings.normalize_reward:
            return vec
        from stable_baselines3.common.vec_env import VecNormalize

        return VecNormalize(vec, norm_obs=False, norm_reward=True, gamma=self.settings.gamma)

    def _build_model(self, vec):
        from stable_baselines3 import PPO as SB3PPO

        s = self.settings
        return SB3PPO("MlpPolicy", vec, n_steps=s.n_steps, batch_size=s.batch_size,
                      n_epochs=s.n_epochs, gamma=s.gamma, gae_lambda=s.gae_lambda,
                      learning_rate=s.learning_rate, clip_range=s.clip_range,
                      ent_coef=s.ent_coef, vf_coef=s.vf_coef, max_grad_norm=s.max_grad_norm,
                      use_sde=s.use_sde, sde_sample_freq=s.sde_sample_freq,
                      policy_kwargs=policy_kwargs(s), seed=self.seed, device="cpu", verbose=0)

    def _build_policy(self, obs_space, act_space):
        """SB3's ``ActorCriticPolicy`` with the architecture the settings name (CPU)."""
        import torch
        from stable_baselines3.common.policies import ActorCriticPolicy

        return ActorCriticPolicy(obs_space, act_space, lambda _: 0.0,
                                 use_sde=bool(self.settings.use_sde),
                                 **policy_kwargs(self.settings)).to(torch.device("cpu"))

    def _mean_action(self, obs):
        return self.model.policy.get_distribution(obs).distribution.mean

    # -- checkpoints ------------------------------------------------------------------------------
    def _extra_training(self) -> dict[str, Any]:
        """The reward normaliser's running statistics (Adam's state is the zip's
        ``policy.optimizer.pth``)."""
        rms = getattr(self.model.get_env(), "ret_rms", None)
        return {"ret_rms": None if rms is None else {"mean": float(np.asarray(rms.mean)),
                                                     "var": float(np.asarray(rms.var)),
                                                     "count": float(rms.count)}}

    def _restore_extra(self, arrays: dict[str, Any], training: dict[str, Any]) -> None:
        """Adam's state, SB3's update counter and the reward normaliser put back."""
        rms = training["ret_rms"]
        rms = None if rms is None else {k: float(rms[k]) for k in ("mean", "var", "count")}
        if rms is not None and not all(np.isfinite(list(rms.values()))):
            raise ValueError("the reward normaliser's statistics are not finite")
        policy = self.model.policy
        sb3_files.check_optimizer_state(arrays[sb3_files.OPTIMIZER_KEY],
                                        list(policy.parameters()), "policy.optimizer.pth")
        policy.optimizer.load_state_dict(arrays[sb3_files.OPTIMIZER_KEY])
        # SB3 logs train/n_updates from its counter (one per epoch; no public setter)
        self.model._n_updates = self._updates * self.settings.n_epochs
        vec = self.model.get_env()
        if rms is not None and hasattr(vec, "ret_rms"):
            vec.ret_rms.mean, vec.ret_rms.var = np.float64(rms["mean"]), np.float64(rms["var"])
            vec.ret_rms.count = rms["count"]
