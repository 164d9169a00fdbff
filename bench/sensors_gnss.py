"""What the GNSS sources and the MAVLink injection cost: per control period, and on their reader threads.

:func:`gnss_poll_costs` is a plain function for the ``sensors`` benchmark
(``fcd bench sensors``, which calls it and prints its figures beside the IIO
sources and the AHRS).  For each source it measures, with ``time.perf_counter``
around single calls, after a warm-up:

``<source>.poll``
    one :meth:`poll` in the control period with one fix waiting (what a period
    that received a fix pays; the other periods find the queue empty, cheaper);
``<source>.decode``
    the reader thread's decoding of one receiver epoch: for gpsd the TPV and SKY
    reports of one fix, for NMEA the RMC, GGA, GSA, three GSV and GST sentences of
    one fix, for UBX one NAV-PVT frame (pyubx2 parses it);
``injection.<MESSAGE>``
    :meth:`InjectionSource.offer` of one message on the MAVLink I/O thread
    (decode, FRD/NED conversion, queue), and ``injection.poll`` in the period
    with one HIL_SENSOR's four samples waiting.

Each entry is ``{"p50_us", "p99_us", "runs", "thread"}``; ``thread`` says whose
time it is ("control": inside the period's budget; "reader" / "io": off it).
"""

from __future__ import annotations

import json
import time

from bench.registry import percentile_us

__all__ = ["gnss_poll_costs"]


def _entry(call, runs: int, thread: str, setup=None) -> dict:
    """p50 / p99 of ``call()`` alone; ``setup()``, untimed, runs before each call."""
    clock = time.perf_counter
    durations = []
    for k in range(min(200, runs) + runs):  # the first calls warm up
        if setup is not None:
            setup()
        t0 = clock()
        call()
        durations.append(clock() - t0)
    durations = durations[-runs:]
    return {"p50_us": round(percentile_us(durations, 50), 2), "p99_us": round(percentile_us(durations, 99), 2),
            "runs": runs, "thread": thread}


def _gnss_inputs():
    from pyubx2 import GET, UBXMessage

    from fcd.messages import GnssSample
    from sitl.sensors.nmea_log import DEFAULT_START_UTC, epoch_sentences

    fix = GnssSample(0.0, 3.3752, -76.5335, 980.0, 1.5, 2.5, 3, 12)
    gpsd = (json.dumps({"class": "TPV", "device": "/dev/ttyAMA0", "mode": 3, "time": "2026-12-16T08:00:00.000Z",
                        "ept": 0.005, "lat": 3.3752, "lon": -76.5335, "altHAE": 990.0, "altMSL": 980.0,
                        "epx": 2.9, "epy": 3.1, "epv": 4.9, "track": 10.0, "speed": 0.1, "climb": 0.0}) + "\n"
            + json.dumps({"class": "SKY", "hdop": 0.8, "nSat": 14, "uSat": 12}) + "\n").encode()
    nmea = "".join(epoch_sentences(fix, DEFAULT_START_UTC)).encode()
    ubx = UBXMessage("NAV", "NAV-PVT", GET, year=2026, month=12, day=16, hour=8, validDate=1, validTime=1, fixType=3,
                     gnssFixOk=1, numSV=12, lat=3.3752, lon=-76.5335, hMSL=980000, hAcc=1500,
                     vAcc=2500).serialize()
    return fix, {"gpsd": gpsd, "nmea": nmea, "ubx": ubx}


def _injection_messages() -> dict:
    from fcd.mavlink.dialect import mavlink

    zeros = [0.0] * 21
    return {
        "HIL_SENSOR": mavlink.MAVLink_hil_sensor_message(1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 900.0,
                                                         0.0, 0.0, 20.0, 0x1FFF),
        "HIL_GPS": mavlink.MAVLink_hil_gps_message(0, 3, 33752000, -765335000, 980250, 120, 180, 0, 0, 0, 0, 0, 11),
        "GPS_INPUT": mavlink.MAVLink_gps_input_message(1, 0, 0, 3_600_000, 2450, 3, 33752000, -765335000, 980.5,
                                                       0.8, 1.2, 0.0, 0.0, 0.0, 0.1, 1.5, 2.5, 13),
        "ATT_POS_MOCAP": mavlink.MAVLink_att_pos_mocap_message(1, (1.0, 0.0, 0.0, 0.0), 1.0, 2.0, -3.0, zeros),
        "VISION_POSITION_ESTIMATE": mavlink.MAVLink_vision_position_estimate_message(1, 4.0, 5.0, -1.0, 0.1, -0.2,
                                                                                     0.3, zeros, 0),
    }


def gnss_poll_costs(runs: int = 5000) -> dict[str, dict]:
    """p50 / p99 [us] of each GNSS source's poll and decode, and of the injection's offer and poll.

    Parameters
    ----------
    runs : int
        Timed calls per figure, >= 100.

    Returns
    -------
    dict
        ``{name: {"p50_us": float, "p99_us": float, "runs": int, "thread": str}}``.

    Examples
    --------
    >>> costs = gnss_poll_costs(runs=100)
    >>> sorted(costs)[:4], costs["gpsd.poll"]["thread"]
    (['gpsd.decode', 'gpsd.poll', 'injection.ATT_POS_MOCAP', 'injection.GPS_INPUT'], 'control')
    """
    from fcd.sensors.gnss.gpsd import GpsdDecoder, GpsdSource
    from fcd.sensors.gnss.nmea import NmeaDecoder, NmeaSource
    from fcd.sensors.gnss.ubx import UbxDecoder, UbxSource
    from fcd.sensors.injection import InjectionSource

    if runs < 100:
        raise ValueError(f"runs {runs!r}: >= 100")
    fix, epochs = _gnss_inputs()
    out: dict[str, dict] = {}
    sources = {"gpsd": (GpsdSource(), GpsdDecoder()), "nmea": (NmeaSource("/dev/null"), NmeaDecoder()),
               "ubx": (UbxSource("/dev/null"), UbxDecoder())}
    for name, (source, decoder) in sources.items():  # never started: the queue is filled as the reader would
        out[f"{name}.poll"] = _entry(lambda source=source: source.poll(0.0), runs, "control",
                                     setup=lambda source=source: source._deliver([fix]))
        data = epochs[name]
        out[f"{name}.decode"] = _entry(lambda decoder=decoder, data=data: decoder.feed(data, 1.0), runs, "reader")
        assert decoder.errors == 0, f"{name}: the benchmark's epoch was refused"
    injection = InjectionSource(clock=lambda: 1.0)
    messages = _injection_messages()
    for kind, message in messages.items():
        out[f"injection.{kind}"] = _entry(lambda message=message: injection.offer(message), runs, "io",
                                          setup=lambda: injection.poll(1.0))
    out["injection.poll"] = _entry(lambda: injection.poll(1.0), runs, "control",
                                   setup=lambda: injection.offer(messages["HIL_SENSOR"]))
    assert injection.decoder.errors == 0
    return out
