"""SAC (stable-baselines3) as gpslab's off-policy direct-policy-search baseline.

PPO (:mod:`gpslab.algos.ppo`) is the baseline of thesis 4.3; the sample-efficient direct method
of the field is off-policy SAC (rl-zoo's tuned SAC reaches about -157 on ``Pendulum-v1`` after
20k env steps, its PPO -172 after 100k), so ``gps-train ... algo=sac`` runs it under the same
contract: the same envs, conditions (:class:`ConditionResets`), measures and learning curves,
the same safe zip (no unpickling), checkpoints and ``resume=``.

Example::

    import gymnasium, gpslab
    from gpslab.algos import SAC

    env = gymnasium.make("Pendulum-v1")
    model = SAC(env, seed=0, total_timesteps=20_000).learn()
    path = model.save("sac_pendulum")               # sac_pendulum.zip
    model = SAC.load(path, env=env)                  # no code from the file runs
    action, _ = model.predict(env.reset(seed=1)[0])

Seeds: ``seed`` seeds SB3 (torch, the env copies' resets, the random warm-up actions, the
replay sampling) and the reset draw, so the same seed on the same machine gives the same run.

**The file.** SB3's own zip plus ``gpslab.json`` (:mod:`gpslab.algos.sb3_files`);
:meth:`SAC.load` rebuilds SB3's ``SACPolicy`` (actor, critics, target critics) from the header
and reads ``policy.pth`` with ``torch.load(weights_only=True)``.

**Checkpoints.** ``checkpoint.zip`` every ``checkpoint_freq`` env steps (default 10,000) and at
the end: the policy, the three Adam states (actor, critics, entropy coefficient), the entropy
coefficient, SB3's gradient-step and episode counters and the replay buffer's filled part as
``replay_buffer.npz`` (plain arrays, read with ``allow_pickle=False``). A resumed run continues
with the whole buffer; its env copies start new episodes and the random streams restart from
the seed, so it is not bit-identical to an uninterrupted run; nothing completed is lost.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.algos import sb3_files
from gpslab.algos.ppo_settings import ACTIVATIONS
from gpslab.algos.sac_settings import SACSettings
from gpslab.algos.sb3_base import ConditionResets, SB3Algorithm

__all__ = ["SAC", "ConditionResets"]

#: SB3 dumps a log row every this many finished episodes (its default for off-policy methods)
LOG_INTERVAL = 4
#: the replay buffer's arrays a checkpoint holds
BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_BUFFER = "train.replay_buffer"


def policy_kwargs(s: SACSettings) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` of the architecture of settings ``s``."""
    import torch

    return {"net_arch": list(s.net_arch), "activation_fn": getattr(torch.nn, ACTIVATIONS[
        s.activation]), "log_std_init": float(s.log_std_init)}


class SAC(SB3Algorithm, name="sac"):
    """stable-baselines3 SAC on a gpslab (or any Gymnasium) env, SB3-style.

    Parameters and attributes: :class:`gpslab.algos.sb3_base.SB3Algorithm`; ``settings`` is a
    :class:`SACSettings` (``SAC(env, total_timesteps=20_000)`` overrides single options).
    ``iterations`` in :meth:`summary` counts gradient steps.
    """

    settings_class = SACSettings
    sb3_name = "SAC"
    train_members = {"actor.optimizer.pth": "train.actor_optimizer",
                     "critic.optimizer.pth": "train.critic_optimizer",
                     "ent_coef_optimizer.pth": "train.ent_coef_optimizer",
                     "pytorch_variables.pth": "train.variables",
                     "replay_buffer.npz": _BUFFER}
    optional_members = ("ent_coef_optimizer.pth",)  # only with a learned coefficient

    def _build_model(self, vec):
        from stable_baselines3 import SAC as SB3SAC

        s = self.settings
        ent = f"auto_{s.ent_coef_init}" if s.ent_coef is None else float(s.ent_coef)
        target = "auto" if s.target_entropy is None else float(s.target_entropy)
        return SB3SAC("MlpPolicy", vec, learning_rate=s.learning_rate, buffer_size=s.buffer_size,
                      learning_starts=s.learning_starts, batch_size=s.batch_size, tau=s.tau,
                      gamma=s.gamma, train_freq=s.train_freq, gradient_steps=s.gradient_steps,
                      ent_coef=ent, target_entropy=target, use_sde=s.use_sde,
                      sde_sample_freq=s.sde_sample_freq, policy_kwargs=policy_kwargs(s),
                      seed=self.seed, device="cpu", verbose=0)

    def _build_policy(self, obs_space, act_space):
        """SB3's ``SACPolicy`` with the architecture the settings name (CPU)."""
        import torch
        from stable_baselines3.sac.policies import SACPolicy

        return SACPolicy(obs_space, act_space, lambda _: 0.0, use_sde=bool(self.settings.use_sde),
                         **policy_kwargs(self.settings)).to(torch.device("cpu"))

    def _learn_kwargs(self) -> dict[str, Any]:
        return {"log_interval": LOG_INTERVAL}

    def _rows_after_rollout(self) -> int:
        return int(self.model._episode_num) // LOG_INTERVAL

    def _iterations(self) -> int:
        return int(self.model._n_updates)

    # -- the warm start: SB3's actor squashes its mean into [-1, 1] (the scaled action space)
    def _mean_action(self, obs):
        return self.model.actor(obs, deterministic=True)

    def _action_targets(self, actions: np.ndarray) -> np.ndarray:
        # tanh never reaches the bounds: aim just inside them
        return np.clip(self.model.policy.scale_action(actions), -0.995, 0.995)

    def _keep_teacher_data(self, data) -> None:
        """The teacher's transitions go into the replay buffer (as SB3 stores its own: scaled
        actions, timeouts flagged), so the critics learn from them too; with ``n_envs`` copies
        they fill the buffer's env columns row by row (a remainder short of a row is left
        out), each transition once."""
        rb, n = self.model.replay_buffer, self.settings.n_envs
        scaled = self.model.policy.scale_action(data.actions)
        done = np.logical_or(data.terminated, data.truncated)
        timeout = np.logical_and(data.truncated, np.logical_not(data.terminated))
        for i in range(0, len(data.obs) - n + 1, n):
            j = slice(i, i + n)
            rb.add(data.obs[j], data.next_obs[j], scaled[j], np.asarray(data.rewards[j]),
                   done[j], [{"TimeLimit.truncated": bool(t)} for t in timeout[j]])

    # -- checkpoints ------------------------------------------------------------------------------
    def _buffer_used(self) -> int:
        rb = self.model.replay_buffer
        return int(rb.buffer_size if rb.full else rb.pos)

    def _train_arrays(self) -> dict[str, dict[str, np.ndarray]]:
        """The replay buffer's filled part, ``replay_buffer.npz``."""
        rb, n = self.model.replay_buffer, self._buffer_used()
        return {"replay_buffer.npz": {k: getattr(rb, k)[:n] for k in BUFFER_FIELDS}}

    def _extra_training(self) -> dict[str, Any]:
        rb = self.model.replay_buffer
        return {"buffer_pos": int(rb.pos), "buffer_full": bool(rb.full),
                "n_updates": int(self.model._n_updates),
                "episodes": int(self.model._episode_num)}

    def _restore_extra(self, arrays: dict[str, Any], training: dict[str, Any]) -> None:
        """The optimizers' states, the entropy coefficient, SB3's counters and the replay
        buffer put back, each checked against the rebuilt model first."""
        import torch

        m = self.model
        pairs = [("actor.optimizer.pth", "train.actor_optimizer", m.actor),
                 ("critic.optimizer.pth", "train.critic_optimizer", m.critic)]
        for member, key, net in pairs:
            sb3_files.check_optimizer_state(arrays[key], list(net.parameters()), member)
        vars_ = arrays["train.variables"]
        if not isinstance(vars_, dict):
            raise ValueError("pytorch_variables.pth does not hold a dict of tensors")
        if m.ent_coef_optimizer is not None:
            opt = arrays.get("train.ent_coef_optimizer")
            if opt is None:
                raise ValueError("the checkpoint has no ent_coef_optimizer.pth, but its "
                                 "settings learn the entropy coefficient")
            sb3_files.check_optimizer_state(opt, [m.log_ent_coef], "ent_coef_optimizer.pth")
            sb3_files.check_state_dict({"log_ent_coef": vars_.get("log_ent_coef")},
                                       {"log_ent_coef": m.log_ent_coef.detach()},
                                       "pytorch_variables.pth")
        n_updates, episodes = int(training["n_updates"]), int(training["episodes"])
        pos, full = int(training["buffer_pos"]), training["buffer_full"]
        rb = m.replay_buffer
        if not isinstance(full, bool) or not 0 <= pos < rb.buffer_size or n_updates < 0 \
                or episodes < 0:
            raise ValueError(f"the replay buffer's position {pos} / full {full!r} or the "
                             f"counters do not fit a buffer of {rb.buffer_size}")
        buf = arrays[_BUFFER]
        n = rb.buffer_size if full else pos
        for k in BUFFER_FIELDS:
            want = getattr(rb, k)
            got = buf.get(k)
            if got is None or got.dtype != want.dtype or got.shape != (n, *want.shape[1:]):
                raise ValueError(f"replay_buffer.npz: {k} is "
                                 f"{None if got is None else (got.dtype, got.shape)}, the "
                                 f"buffer needs {(want.dtype, (n, *want.shape[1:]))}")
            if want.dtype.kind == "f" and not np.isfinite(got).all():
                raise ValueError(f"replay_buffer.npz: {k} holds NaN or inf")
        # everything checked: put it back
        for _member, key, net in pairs:
            net.optimizer.load_state_dict(arrays[key])
        if m.ent_coef_optimizer is not None:
            m.ent_coef_optimizer.load_state_dict(arrays["train.ent_coef_optimizer"])
            with torch.no_grad():
                m.log_ent_coef.copy_(vars_["log_ent_coef"])
        for k in BUFFER_FIELDS:
            getattr(rb, k)[:n] = buf[k]
        rb.pos, rb.full = pos, full
        m._n_updates, m._episode_num = n_updates, episodes
