"""The ground station's only way to a vehicle: MAVLink through pymavlink.

:class:`~gcs_tui.link.connection.MavlinkConnection` owns the socket or serial port,
a reader thread and the heartbeat; :class:`~gcs_tui.link.vehicle.Vehicle` turns it
into telemetry streams and awaitable commands with timeouts, retries and typed
errors (:mod:`gcs_tui.link.errors`).  Nothing here imports fcd: the same code flies
any ArduCopter-compatible vehicle.
"""

from gcs_tui.link.connection import MavlinkConnection
from gcs_tui.link.errors import CommandRefused, CommandTimeout, LinkError, MissionError, ParamRefused
from gcs_tui.link.state import VehicleState
from gcs_tui.link.vehicle import Vehicle

__all__ = ["MavlinkConnection", "Vehicle", "VehicleState", "LinkError", "CommandTimeout", "CommandRefused",
           "MissionError", "ParamRefused"]
