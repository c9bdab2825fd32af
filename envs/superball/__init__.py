"""SUPERball-MJCF: a MuJoCo model of NASA's SUPERball six-bar tensegrity robot.

``gymnasium.make("gpslab/SUPERball-MJCF-v0", **kwargs)`` makes :class:`SuperballEnv`; see
``docs/superball.md`` for the model, the env API and measured figures.

- :class:`SuperballParams`, :class:`SuperballModel` (``model.py``): parameters, topology, the
  MJCF built with ``mujoco.MjSpec`` (``export_xml``), cached resting poses.
- :class:`SuperballEnv`, :class:`SuperballCost` (``env.py``): the env and its task cost; also
  the gpslab simulator interface (``get_state``/``set_state``/``step_state``/``rollout``/
  ``dynamics_jacobians``/``state_difference``).
- :class:`ScriptedGait` (``gait.py``): the scripted rolling baseline.
- :func:`record_video` (:mod:`gpslab.envs.rendering`, shared by all envs): mp4 of a rollout.
"""

from gpslab.envs.rendering import record_video
from gpslab.envs.superball.env import ACTION_MODES, OBS_MODES, SuperballCost, SuperballEnv
from gpslab.envs.superball.gait import ScriptedGait
from gpslab.envs.superball.model import SuperballModel, SuperballParams, Topology, ideal_nodes

__all__ = [
    "ACTION_MODES",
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
