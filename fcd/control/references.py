"""Reference trajectories that designs are judged by: the tuning procedure offline, the scenarios in SITL.

The thesis's GNSS scenario (``gnss-square`` of :mod:`sitl.scenarios.library`) goes round a
square; :mod:`fcd.control.tuning` judges the GNSS-mode candidates on the same reference,
so both take it from here.
"""

from __future__ import annotations

__all__ = ["square_reference", "GNSS_SQUARE", "GNSS_SQUARE_END_S", "GNSS_SQUARE_DURATION_S"]


def square_reference(t_s: float, start_s: float, side_m: float, speed_mps: float, pause_s: float,
                     laps: int) -> tuple[float, float, float, float]:
    """Reference (x, y, x', y') going round a square from the origin: east, north, west, south.

    The reference moves corner to corner at ``speed_mps`` and waits ``pause_s`` at
    each corner, for ``laps`` laps, then stays at the origin.

    Examples
    --------
    >>> square_reference(0.0, 0.0, 2.0, 0.5, 2.0, 3)
    (0.0, 0.0, 0.0, 0.0)
    >>> square_reference(4.5, 0.0, 2.0, 0.5, 2.0, 3), square_reference(7.0, 0.0, 2.0, 0.5, 2.0, 3)
    ((2.0, 0.0, 0.0, 0.0), (2.0, 0.5, 0.0, 0.5))
    """
    corners = ((0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m))
    move_s = side_m / speed_mps
    leg_s = move_s + pause_s
    t = t_s - start_s
    if t <= 0.0 or t >= 4 * laps * leg_s:
        return (0.0, 0.0, 0.0, 0.0)
    leg, into = divmod(t, leg_s)
    a, b = corners[int(leg) % 4], corners[(int(leg) + 1) % 4]
    moving = into < move_s
    frac = into / move_s if moving else 1.0
    rate = speed_mps / side_m if moving else 0.0
    return (a[0] + frac * (b[0] - a[0]), a[1] + frac * (b[1] - a[1]),
            rate * (b[0] - a[0]), rate * (b[1] - a[1]))


#: The GNSS scenario's square (:func:`square_reference`'s arguments): from 5 s, a 2 m square at
#: 0.5 m/s with a 2 s pause at each corner, three laps.
GNSS_SQUARE = {"start_s": 5.0, "side_m": 2.0, "speed_mps": 0.5, "pause_s": 2.0, "laps": 3}
#: When the square's last lap ends [s].
GNSS_SQUARE_END_S = GNSS_SQUARE["start_s"] + 4 * GNSS_SQUARE["laps"] * (
    GNSS_SQUARE["side_m"] / GNSS_SQUARE["speed_mps"] + GNSS_SQUARE["pause_s"])
#: The GNSS scenario's length: the square, then 5 s at the origin [s].
GNSS_SQUARE_DURATION_S = GNSS_SQUARE_END_S + 5.0
