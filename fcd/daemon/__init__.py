"""The daemon: the process shell around the flight core (:mod:`fcd.flight`).

``fcd run``'s command line and config, the runtime (the control thread and the I/O
event loop), the periodic task table, systemd notification and the service that
changes parameters in flight.
"""
