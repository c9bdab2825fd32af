"""Simple-pendulum tasks of thesis section 3.5, as Gymnasium environments.

Physics (3.5.1): ``tau = m l^2 thdd + b thd + m g l sin(th)``. The angle ``th`` is measured from
the hanging position: ``th = 0`` hangs down, ``th = pi`` is upright. One step of ``dt`` seconds
integrates with semi-implicit Euler by default (velocity first, then angle with the new
velocity) or classic RK4 with the torque held constant (``integrator="rk4"``). After each step
the angle is wrapped to [-pi, pi), the velocity clipped to [-max_speed, max_speed] (for the
semi-implicit step before the angle update, as in Gymnasium's pendulum, so the angle moves
with the clipped velocity) and the torque is always clipped to [-max_torque, max_torque]
before it acts.

Three registered tasks share this physics and differ only in their cost object:

================================== ================================================ ===========
id                                 cost (reward = -cost)                            thesis
================================== ================================================ ===========
gpslab/Pendulum-track-state-v0     :class:`TrackStateCost` (3 modes)                3.5.2, 3.5.3
gpslab/Pendulum-energy-v0          :class:`EnergyCost`                              3.5.4
gpslab/Pendulum-custom-behavior-v0 :class:`CustomBehaviorCost`                      3.5.5
================================== ================================================ ===========

Observation: ``[cos th, sin th, thd]`` (float32); it is not the state, ``state_from_observation``
maps it to ``(th, thd)`` (``observation_is_state = False``). Action: torque (N m), shape (1,),
the same units as the simulator's control (``action_to_control`` is the identity,
``control_to_action`` clips to the torque limits). An episode lasts ``horizon`` steps and then
truncates; the last step's reward also carries the terminal cost, so the episode return equals
``-J`` of the trajectory. ``info`` has the raw ``state``, the time index ``t`` and the cost terms
``running_cost`` / ``terminal_cost``.

Example::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only",
                         horizon=137, max_torque=5.0)
    obs, info = env.reset(seed=0)                       # starts at (pi/2, 0)
    obs, reward, terminated, truncated, info = env.step([1.0])

Every env also implements :class:`gpslab.simulator.Simulator` (``get_state``, ``set_state``,
batched ``step_state``, ``state_difference``) and analytic ``dynamics_jacobians`` /
``dynamics_hessians`` for the semi-implicit Euler step, so iLQR and DDP can drive it; the
analytic derivatives simulate nothing (``jacobian_transitions = 0``).

Modules: ``physics`` (:class:`PendulumPhysics`), ``costs`` (the task costs), ``kernels`` (the
compiled numba kernels: native step / difference, Jacobians, track-cost values and
derivatives), ``env`` (:class:`PendulumEnv`, the task envs, the rgb renderer).
"""

from gpslab.envs.pendulum.costs import CustomBehaviorCost, EnergyCost, TrackStateCost
from gpslab.envs.pendulum.env import (
    PendulumCustomBehaviorEnv,
    PendulumEnergyEnv,
    PendulumEnv,
    PendulumTrackStateEnv,
)
from gpslab.envs.pendulum.physics import PendulumPhysics

__all__ = [
    "CustomBehaviorCost",
    "EnergyCost",
    "PendulumCustomBehaviorEnv",
    "PendulumEnergyEnv",
    "PendulumEnv",
    "PendulumPhysics",
    "PendulumTrackStateEnv",
    "TrackStateCost",
]
