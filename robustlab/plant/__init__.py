"""The plant interface: a gymnasium env for a plant in another process, and a server for one.

:class:`RemotePlantEnv` talks to a plant over a local socket in JSON lines
(:mod:`robustlab.plant.protocol`); :class:`PlantServer` serves any gymnasium env that way, the
IP02 twin by default, in ``lockstep`` or ``realtime`` mode.
"""

from robustlab.plant.client import CONNECTION_LOST, PlantConnectionError, RemotePlantEnv
from robustlab.plant.server import PlantServer

__all__ = ["CONNECTION_LOST", "PlantConnectionError", "PlantServer", "RemotePlantEnv"]
