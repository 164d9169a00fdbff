"""The flight core: pure, one call per control period, and what it is made of.

:class:`fcd.flight.core.FlightCore` takes the sensor samples of a period and returns
its output (motor commands, estimate, health); the arming checks, failsafes, geofence,
land detector, hover-thrust learner and sensor front end are its parts, and
:func:`fcd.flight.period.run_period` is the loop body every runner shares against the
hardware interface (:mod:`fcd.flight.hardware`).  Nothing here does I/O or knows of
MAVLink, threads or the process it runs in: that shell is :mod:`fcd.daemon`.
"""
