"""Settings of :class:`gpslab.algos.MDGPS`: every option's default, type and range, once.

Light on purpose (no torch, no scikit-learn): the Hydra configs import it to register the
defaults as ``algo/mdgps_settings``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from gpslab.settings import Settings, check_bool, check_choice, check_float, check_int, register

__all__ = ["INITS", "MDGPSSettings", "TEACHERS", "VARIANTS", "register_configs"]

#: initial controllers: iLQR per condition (its transitions counted), the same from a
#: planner's plan, model-free (a constant control with exploration noise, no model), or the
#: env's own baseline controller (``sim.baseline_policy()``, e.g. SUPERball's scripted gait)
#: rolled out once per condition (counted) as the mean, with exploration noise; or closed-loop
#: MPC from each condition (``mpc`` options; :mod:`gpslab.algos.mdgps.mpc_guide`)
INITS = ("ilqr", "rrt", "sst", "modelfree", "baseline", "mpc")
#: what the S-step fits the network to: the local controllers (MDGPS), or MPC's actions at the
#: states the network itself visits (``"mpc"``: the DAgger / PLATO view)
TEACHERS = ("none", "mpc")
#: MPCSettings fields MDGPS sets itself (MPC's episode is MDGPS's horizon)
_MPC_OWN = ("horizon",)


def _mpc_options(value):
    """MPC's options of ``init="mpc"`` / ``teacher="mpc"``: MPCSettings' defaults updated by
    ``value`` (checked there), less the episode length, which is MDGPS's ``horizon``."""
    from gpslab.algos.mpc_settings import MPCSettings

    if value is None:
        value = {}
    if not isinstance(value, dict) and hasattr(value, "items"):
        value = dict(value.items())  # an OmegaConf node
    if not isinstance(value, dict):
        raise ValueError(f"mpc must be a mapping of MPCSettings options, got {value!r}")
    if "horizon" in value:
        raise ValueError("mpc.horizon is set by MDGPS itself (its horizon); the planning "
                         "window is mpc.window")
    full = MPCSettings.from_dict(value, where="mpc.").to_dict()
    return {k: v for k, v in full.items() if k not in _MPC_OWN}
#: "mdgps": C-step against the global policy's linearisation, then the S-step (the default);
#: "trajopt": trajectory optimisation only, C-step against the previous controller, no network
VARIANTS = ("mdgps", "trajopt")


@dataclasses.dataclass(frozen=True)
class MDGPSSettings(Settings):
    """Options of MDGPS (thesis ch. 4; Montgomery & Levine 2016; Levine & Abbeel 2014).

    Attributes
    ----------
    horizon : int or None
        Steps T per sample; None: the env's ``horizon``.
    iterations : int >= 1
        MDGPS iterations (sample -> fit dynamics -> linearise policy -> C-step -> S-step).
    samples_per_condition : int >= 1
        Rollouts per condition and iteration (cbfinn/gps: 5 for the pendulum-sized tasks).
    variant : "mdgps" | "trajopt"
    on_policy : bool
        Sample from the network (with its variance) after iteration 0 instead of from the
        local controllers (off-policy, the default).
    kl_step : float > 0
        epsilon, the KL bound of the C-step as a mean per time step, before the step multiplier
        (0.2 suits the pendulum at 100 Hz; cbfinn/gps used 1.0 on SUPERball at 10 Hz).
    min_step_mult, max_step_mult : float > 0
        Bounds of the per-condition step multiplier adapted by Montgomery & Levine's rule.
    init : "ilqr" | "rrt" | "sst" | "modelfree" | "baseline" | "mpc"
        Initial controllers (see :data:`INITS`). ``"mpc"``: ``mpc_rollouts`` closed-loop MPC
        rollouts from each condition (:func:`gpslab.algos.mdgps.mpc_guide.mpc_controllers`):
        their mean states and controls are the reference, the planner's first-step gains
        (iLQR) or a regression of the controls on the states (sampling planner, with at least 2
        rollouts) the feedback, ``init_var`` the exploration noise.
    mpc : dict
        Options of that MPC and of the teacher (any :class:`gpslab.algos.mpc_settings.
        MPCSettings` field but ``horizon``, which is MDGPS's): ``window``, ``planner``,
        ``iterations_per_step``, ``terminal``, ``lqr_start``, ``ilqr``, ``sampling``, ...;
        filled in from MPCSettings' defaults.
    mpc_rollouts : int >= 1
        Closed-loop MPC rollouts per condition of ``init="mpc"`` (the planner's own noise and
        ``init_var`` action noise on all but the first make them differ). 1 suits the iLQR
        planner (its gains come with the plan).
    teacher : "none" | "mpc"
        ``"mpc"``: after the first iteration every sample is drawn from the network's own
        closed loop (with its variance), MPC relabels each visited state with the control it
        would apply, and the S-step fits the network to every relabelled state so far (DAgger's
        aggregate; PLATO's view of MPC-guided policy search). The dynamics fit and C-step are
        then skipped (nothing uses their controllers). ``"none"``: MDGPS as in the thesis.
    continue_conditions : bool
        Add, for every given condition, one that starts where a sample of it ended in the
        previous iteration (sample 0; at first where its initial controller's reference ends),
        moved by the env's ``canonical_state`` when it has one (SUPERball: centroid back over
        the origin). The policy then learns to keep going, not one episode from rest (Zhang et
        al. 2017 trained SUPERball so: 6 reset + 6 continuing conditions).
    init_var : float > 0
        Variance (control units^2) of the initial controllers' exploration noise.
    init_value : float
        Mean control of the model-free initial controller and the constant initialisation of
        iLQR (0: zeros).
    init_ilqr_iterations : int >= 1
        iLQR iterations for ``init="ilqr"`` / planner inits.
    planner_iterations : int >= 1
        Tree extensions of the planner for ``init="rrt"`` / ``"sst"``.
    max_clusters, min_samples_per_cluster, max_samples : int >= 1
        The GMM dynamics prior: at most max_clusters components, at least that many samples
        per component, the last max_samples trajectories per condition kept (thesis 4.2).
    prior_strength : float > 0
        Weight of the NIW prior in the dynamics and policy fits.
    hidden : list of int
        Hidden layer widths of the policy MLP.
    activation : "relu" | "tanh"
    policy_iterations, batch_size : int >= 1
        Adam steps (with ``policy_holdout``: at most) and minibatch size of each S-step.
    policy_holdout : float in [0, 0.5)
        Fraction of each S-step's points kept out of its minibatches to stop it early: from
        a quarter of ``policy_iterations`` on, their loss every 50 steps; stop after
        ``policy_patience`` checks without a 0.1 % improvement and keep the best check's
        weights (:meth:`GaussianMLPPolicy.fit`). 0: exactly ``policy_iterations`` steps on all
        points (the thesis setting).
    policy_patience : int >= 1
    sampler : "local" | "ray"
        Where the simulator steps: in this process, or on ``ray_workers`` Ray actors (one
        control step's rows split among them; results equal the local ones,
        :mod:`gpslab.ray_sim`), on a local Ray instance or the cluster at ``ray_address``.
    ray_workers : int >= 1
    ray_address : str or None
    lr, weight_decay : float
        Adam's learning rate (> 0) and weight decay (>= 0).
    time_input : bool
        Give the network the time step as an input (``t / T``) next to the observation: the
        policy then tracks a time-indexed behaviour (thesis 4.4.1: "a global policy that tracks
        an input trajectory"), and ``predict`` keeps the time index in SB3's ``state``. False
        (default): a memoryless policy of the observation alone (locomotion that keeps going).
    policy_linearization : "jacobian" | "regression"
        How the network is linearised for the C-step (see ``MDGPS._linearize_policy``).
    s_step_targets : "controller" | "residual"
        What the S-step regresses the network onto at the sampled states: the new local
        controllers' means (``"controller"``, Algorithm 3 line 5, the default), or the network's
        own action plus the change the C-step made to its linearisation (``"residual"``: for
        a network that a time-varying linear controller approximates poorly, e.g. SUPERball's
        face-switching gait, the plain targets drag the network towards the linearisation's
        error; the residual ones keep what the network does well and add the improvement).
    dual_variables : bool
        Algorithm 3's dual-variable scheme (the S-step weights each (condition, t) by
        ``lambda_{i,t}``, incremented by ``dual_alpha * KL`` after every S-step) instead of MDGPS's
        uniform weights.
    dual_alpha : float > 0
    """

    horizon: int | None = None
    iterations: int = 10
    samples_per_condition: int = 5
    variant: Literal["mdgps", "trajopt"] = "mdgps"
    on_policy: bool = False
    kl_step: float = 0.2
    min_step_mult: float = 0.01
    max_step_mult: float = 10.0
    init: Literal["ilqr", "rrt", "sst", "modelfree", "baseline", "mpc"] = "ilqr"
    init_var: float = 1.0
    init_value: float = 0.0
    continue_conditions: bool = False
    init_ilqr_iterations: int = 20
    planner_iterations: int = 20000
    max_clusters: int = 20
    min_samples_per_cluster: int = 20
    max_samples: int = 20
    prior_strength: float = 1.0
    hidden: tuple[int, ...] = (64, 64)
    activation: Literal["relu", "tanh"] = "relu"
    policy_iterations: int = 2000
    batch_size: int = 25
    policy_holdout: float = 0.0
    policy_patience: int = 3
    sampler: Literal["local", "ray"] = "local"
    ray_workers: int = 2
    ray_address: str | None = None
    lr: float = 1e-3
    weight_decay: float = 5e-3
    time_input: bool = False
    policy_linearization: Literal["jacobian", "regression"] = "jacobian"
    s_step_targets: Literal["controller", "residual"] = "controller"
    dual_variables: bool = False
    dual_alpha: float = 0.1
    mpc: dict[str, Any] | None = None
    mpc_rollouts: int = 1
    teacher: Literal["none", "mpc"] = "none"

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        for name in ("iterations", "samples_per_condition", "init_ilqr_iterations",
                     "planner_iterations", "max_clusters", "min_samples_per_cluster",
                     "max_samples", "policy_iterations", "batch_size", "mpc_rollouts",
                     "policy_patience", "ray_workers"):
            put(self, name, check_int(name, getattr(self, name), 1))
        put(self, "variant", check_choice("variant", self.variant, VARIANTS))
        put(self, "init", check_choice("init", self.init, INITS))
        for name in ("on_policy", "dual_variables", "time_input", "continue_conditions"):
            put(self, name, check_bool(name, getattr(self, name)))
        for name in ("kl_step", "min_step_mult", "max_step_mult", "init_var", "prior_strength",
                     "lr", "dual_alpha"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, low_open=True))
        if self.min_step_mult > self.max_step_mult:
            raise ValueError(f"min_step_mult ({self.min_step_mult!r}) must not exceed "
                             f"max_step_mult ({self.max_step_mult!r})")
        put(self, "init_value", check_float("init_value", self.init_value))
        put(self, "weight_decay", check_float("weight_decay", self.weight_decay, low=0.0))
        put(self, "policy_holdout", check_float("policy_holdout", self.policy_holdout, low=0.0,
                                                high=0.5, high_open=True))
        h = self.hidden
        if isinstance(h, (str, bytes)) or not hasattr(h, "__iter__"):
            raise ValueError(f"hidden must be a list of layer widths, got {h!r}")
        put(self, "hidden", tuple(check_int(f"hidden[{i}]", v, 1) for i, v in enumerate(h)))
        put(self, "activation", check_choice("activation", self.activation, ("relu", "tanh")))
        put(self, "s_step_targets", check_choice("s_step_targets", self.s_step_targets,
                                                 ("controller", "residual")))
        put(self, "policy_linearization", check_choice(
            "policy_linearization", self.policy_linearization, ("jacobian", "regression")))
        if self.variant == "trajopt" and self.on_policy:
            raise ValueError("on_policy=True needs the network: variant='trajopt' has none")
        put(self, "teacher", check_choice("teacher", self.teacher, TEACHERS))
        if self.variant == "trajopt" and self.teacher != "none":
            raise ValueError("teacher='mpc' trains the network: variant='trajopt' has none")
        put(self, "mpc", _mpc_options(self.mpc))
        put(self, "sampler", check_choice("sampler", self.sampler, ("local", "ray")))
        if self.ray_address is not None and not isinstance(self.ray_address, str):
            raise ValueError(f"ray_address must be a string or null, got {self.ray_address!r}")


def register_configs() -> None:
    """Register ``algo/mdgps_settings`` (the defaults above plus ``name: mdgps``) with Hydra;
    its ``mpc`` sub-node is typed by MPCSettings' fields (less ``horizon``)."""
    from gpslab.algos.mpc_settings import MPCSettings
    from gpslab.settings import schema

    # MPC's own ilqr / sampling sub-nodes stay untyped here (checked by MPCSettings)
    mpc = schema(MPCSettings, class_name="MDGPSMPCNode", exclude=_MPC_OWN)
    register("algo", "mdgps_settings", MDGPSSettings, name="mdgps", nested={"mpc": mpc})
