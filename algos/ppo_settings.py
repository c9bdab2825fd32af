"""Settings of :class:`gpslab.algos.PPO` (stable-baselines3 PPO, the direct-policy-search
baseline of thesis 4.3): every option's default, type and range, once.

Light on purpose (no torch, no stable-baselines3): the Hydra configs import it to register the
defaults as ``algo/ppo_settings``.

The defaults are rl-baselines3-zoo's tuned ``Pendulum-v1`` PPO with three changes for
gpslab's 100 Hz tasks (``gamma`` 0.99, ``batch_size`` 256, raw observations); the table of them
and why is docs/ppo.md, "Settings: why these defaults".
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from gpslab.algos.sb3_settings import ACTIVATIONS, SB3Settings, check_network
from gpslab.settings import check_bool, check_float, check_int, register

__all__ = ["ACTIVATIONS", "PPOSettings", "register_configs"]


@dataclasses.dataclass(frozen=True)
class PPOSettings(SB3Settings):
    """Options of :class:`gpslab.algos.PPO` (names and meanings as stable-baselines3's PPO).

    The shared options (``horizon``, ``total_timesteps``, ``eval_freq``, the warm start
    ``bc_*``): :class:`gpslab.algos.sb3_settings.SB3Settings`.

    Attributes
    ----------
    n_envs : int >= 1
        Parallel copies of the env (default 4).
    n_steps, batch_size, n_epochs : int >= 1
        Rollout length per env, minibatch size and epochs per update; ``n_steps * n_envs`` must
        be a multiple of ``batch_size``.
    gamma, gae_lambda : float in (0, 1]
    learning_rate, clip_range : float > 0
    ent_coef, vf_coef : float >= 0
    max_grad_norm : float > 0
    use_sde : bool
        Generalised state-dependent exploration (as rl-zoo's Pendulum settings).
    sde_sample_freq : int >= -1
        Resample the gSDE noise matrix every this many steps (-1: once per rollout).
    log_std_init : float
        Initial log standard deviation of the action noise.
    net_arch : list of int
        Hidden widths of the policy and value networks (separate networks, same widths).
    activation : "tanh" | "relu"
    normalize_reward : bool
        Normalise rewards by a running estimate of the return's scale during training.
    checkpoint_freq : int >= 0
        Env steps between two checkpoints of the run, taken after the update that completes
        them (1, the default: after every update; a save of these networks takes milliseconds;
        0: none).
    """

    n_envs: int = 4
    n_steps: int = 1024
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 1e-3
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    use_sde: bool = True
    sde_sample_freq: int = 4
    log_std_init: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)
    activation: Literal["tanh", "relu"] = "tanh"
    normalize_reward: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        for name in ("n_steps", "batch_size", "n_epochs"):
            put(self, name, check_int(name, getattr(self, name), 1))
        put(self, "sde_sample_freq", check_int("sde_sample_freq", self.sde_sample_freq, -1))
        for name in ("gamma", "gae_lambda"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, high=1.0,
                                        low_open=True))
        for name in ("learning_rate", "clip_range", "max_grad_norm"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, low_open=True))
        for name in ("ent_coef", "vf_coef"):
            put(self, name, check_float(name, getattr(self, name), low=0.0))
        put(self, "log_std_init", check_float("log_std_init", self.log_std_init))
        for name in ("use_sde", "normalize_reward"):
            put(self, name, check_bool(name, getattr(self, name)))
        check_network(self)
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(f"n_steps * n_envs ({self.n_steps} * {self.n_envs}) must be a "
                             f"multiple of batch_size ({self.batch_size})")


def register_configs() -> None:
    """Register ``algo/ppo_settings`` (the defaults above plus ``name: ppo``) with Hydra."""
    register("algo", "ppo_settings", PPOSettings, name="ppo")
