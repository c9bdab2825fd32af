"""SUPERball-MJCF: a MuJoCo model of NASA's SUPERball six-bar tensegrity robot.

``gymnasium.make("gpslab/SUPERball-MJCF-v0", **kwargs)`` makes :class:`SuperballEnv`; see
``docs/superball.md`` for the model, the env API and measured figures.

- :class:`SuperballParams` (``params.py``): every physics parameter; :class:`SuperballModel`
  (``model.py``): the MJCF built from them with ``mujoco.MjSpec`` (``export_xml``), cached
  resting poses; :class:`Topology` and :func:`ideal_nodes` (``topology.py``): the six-bar's
  geometry and combinatorics.
- :class:`SuperballEnv` (``env.py``): the env (observation modes, reset, step, rendering) and
  the maps between observation and state and between action and control;
  :class:`SuperballCost` (``cost.py``): its task cost. The gpslab simulator interface
  (``get_state``/``set_state``/``step_state``/``rollout``/``dynamics_jacobians``/
  ``state_difference``) is :class:`~gpslab.envs.superball.simulator.SuperballSimulatorMixin`
  (``simulator.py``), mixed into the env.
- ``rotations.py``: rotation-vector / quaternion helpers of the state chart and the poses.
- :class:`ScriptedGait` (``gait.py``): the scripted rolling baseline.
- The robot: :class:`SensorNoise` and the sensor suite (``sensors.py``: rod IMUs through an
  attitude filter, encoders, tensions, a position fix; ``obs="robot"``), :class:`Waypoints`
  (``goals.py``: a course driven by setting the goal heading), :class:`ModelRandomization`
  (``randomization.py``: ``randomize=``, a model drawn per reset), :class:`Ground`
  (``terrain.py``: ``ground=``, bumps and a slope).
- :func:`record_video` (:mod:`gpslab.envs.rendering`, shared by all envs): mp4 of a rollout.
"""

from gpslab.envs.rendering import record_video
from gpslab.envs.superball.cost import SuperballCost
from gpslab.envs.superball.env import ACTION_MODES, OBS_MODES, SuperballEnv
from gpslab.envs.superball.gait import ScriptedGait
from gpslab.envs.superball.goals import Waypoints
from gpslab.envs.superball.model import SuperballModel, SuperballParams
from gpslab.envs.superball.randomization import ModelRandomization
from gpslab.envs.superball.sensors import SensorNoise
from gpslab.envs.superball.terrain import Ground
from gpslab.envs.superball.topology import Topology, ideal_nodes

__all__ = [
    "ACTION_MODES",
    "Ground",
    "ModelRandomization",
    "SensorNoise",
    "Waypoints",
    "OBS_MODES",
    "ScriptedGait",
    "SuperballCost",
    "SuperballEnv",
    "SuperballModel",
    "SuperballParams",
    "Topology",
    "ideal_nodes",
    "record_video",
]
