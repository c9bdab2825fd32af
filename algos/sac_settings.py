"""Settings of :class:`gpslab.algos.SAC` (stable-baselines3 SAC, the off-policy
direct-policy-search baseline): every option's default, type and range, once.

Light on purpose (no torch, no stable-baselines3): the Hydra configs import it to register the
defaults as ``algo/sac_settings``.

The defaults are stable-baselines3's SAC defaults with rl-baselines3-zoo's one change for
``Pendulum-v1`` (``learning_rate`` 1e-3); docs/ppo.md, "SAC", says why and lists them.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from gpslab.algos.sb3_settings import SB3Settings, check_network
from gpslab.settings import check_bool, check_float, check_int, register

__all__ = ["SACSettings", "register_configs"]


@dataclasses.dataclass(frozen=True)
class SACSettings(SB3Settings):
    """Options of :class:`gpslab.algos.SAC` (names and meanings as stable-baselines3's SAC).

    The shared options (``horizon``, ``total_timesteps``, ``n_envs``, ``eval_freq``, the warm
    start ``bc_*``): :class:`gpslab.algos.sb3_settings.SB3Settings`.

    Attributes
    ----------
    learning_rate : float > 0
        Adam's step for the actor, the critics and the entropy coefficient.
    buffer_size : int >= 1
        Replay buffer capacity in env steps (a checkpoint holds its filled part).
    learning_starts : int >= 0
        Env steps of uniformly random actions before the first gradient step.
    batch_size : int >= 1
    tau : float in (0, 1]
        Polyak factor of the target critics.
    gamma : float in (0, 1]
    train_freq : int >= 1
        Env steps (per copy) between two training phases.
    gradient_steps : int >= -1
        Gradient steps per training phase (-1: as many as env steps collected).
    ent_coef : float > 0 or None
        Fixed entropy coefficient; None (default): learned towards ``target_entropy``
        (SB3's ``"auto"``), starting at ``ent_coef_init``.
    ent_coef_init : float > 0
    target_entropy : float or None
        None: minus the action dimension (SB3's ``"auto"``).
    use_sde, sde_sample_freq : bool, int >= -1
        Generalised state-dependent exploration.
    log_std_init : float
    net_arch : list of int
        Hidden widths of the actor and of each critic.
    activation : "tanh" | "relu"
    checkpoint_freq : int >= 0
        Env steps between two checkpoints (0: none); each writes the replay buffer's filled
        part, so the default is 10,000 rather than PPO's every update.
    """

    learning_rate: float = 1e-3
    buffer_size: int = 1_000_000
    learning_starts: int = 100
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1
    gradient_steps: int = 1
    ent_coef: float | None = None
    ent_coef_init: float = 1.0
    target_entropy: float | None = None
    use_sde: bool = False
    sde_sample_freq: int = -1
    log_std_init: float = -3.0
    net_arch: tuple[int, ...] = (256, 256)
    activation: Literal["tanh", "relu"] = "relu"
    checkpoint_freq: int = 10_000

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        for name in ("buffer_size", "batch_size", "train_freq"):
            put(self, name, check_int(name, getattr(self, name), 1))
        put(self, "learning_starts", check_int("learning_starts", self.learning_starts, 0))
        for name in ("gradient_steps", "sde_sample_freq"):
            put(self, name, check_int(name, getattr(self, name), -1))
        for name in ("tau", "gamma"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, high=1.0,
                                        low_open=True))
        for name in ("learning_rate", "ent_coef_init"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, low_open=True))
        put(self, "ent_coef", check_float("ent_coef", self.ent_coef, low=0.0, low_open=True,
                                          optional=True))
        put(self, "target_entropy", check_float("target_entropy", self.target_entropy,
                                                optional=True))
        put(self, "log_std_init", check_float("log_std_init", self.log_std_init))
        put(self, "use_sde", check_bool("use_sde", self.use_sde))
        check_network(self)


def register_configs() -> None:
    """Register ``algo/sac_settings`` (the defaults above plus ``name: sac``) with Hydra."""
    register("algo", "sac_settings", SACSettings, name="sac")
