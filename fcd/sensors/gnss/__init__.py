"""GNSS receivers: through gpsd (:mod:`.gpsd`), NMEA 0183 (:mod:`.nmea`) and u-blox UBX (:mod:`.ubx`) on a serial port.

Each is a pure decoder (bytes -> :class:`fcd.messages.GnssSample`) inside the one
threaded shell of :mod:`.stream` (reader thread, queue, loss rule, reconnection).
"""
