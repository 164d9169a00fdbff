"""Real sensor sources (GNSS, IIO inertial sensors, MAVLink injection, host battery).

Each source turns a device or a service into the same typed samples the SITL sensor
models produce (:mod:`fcd.messages`), behind :class:`fcd.sensors.source.SensorSource`.
"""
