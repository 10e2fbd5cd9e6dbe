"""Pydantic models of everything FeedNav sends over Zenoh, REST or files.

Depends on pydantic only, so that a controller can ``pip install`` and import it alone.
"""

from api_schema.actuators import ActuatorState
from api_schema.health import Health, NavigatorHealth, SensorHealth
from api_schema.keys import Keys
from api_schema.pose import Pose

__all__ = ["ActuatorState", "Health", "Keys", "NavigatorHealth", "Pose", "SensorHealth"]
