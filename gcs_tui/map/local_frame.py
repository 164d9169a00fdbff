"""WGS84 degrees to east / north metres around an origin, and back.

The map spans at most a few kilometres, so a tangent plane with the ellipsoid's
radii of curvature at the origin is exact to millimetres there; the ground
station needs no projection library for it.
"""

from __future__ import annotations

import math

__all__ = ["LocalFrame"]

_A_M = 6378137.0
_E2 = 6.69437999014e-3


class LocalFrame:
    """East-north metres around ``(lat0_deg, lon0_deg)``.

    Examples
    --------
    >>> f = LocalFrame(3.3752, -76.5335)
    >>> e, n = f.to_en(3.3753, -76.5335)
    >>> round(e, 3), round(n, 2)
    (0.0, 11.06)
    >>> [round(v, 7) for v in f.to_latlon(e, n)]
    [3.3753, -76.5335]
    """

    def __init__(self, lat0_deg: float, lon0_deg: float) -> None:
        self.lat0_deg, self.lon0_deg = lat0_deg, lon0_deg
        s = math.sin(math.radians(lat0_deg))
        w = 1.0 - _E2 * s * s
        self._m_per_rad_north = _A_M * (1.0 - _E2) / w**1.5
        self._m_per_rad_east = _A_M / math.sqrt(w) * math.cos(math.radians(lat0_deg))

    def to_en(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        return (math.radians(lon_deg - self.lon0_deg) * self._m_per_rad_east,
                math.radians(lat_deg - self.lat0_deg) * self._m_per_rad_north)

    def to_latlon(self, east_m: float, north_m: float) -> tuple[float, float]:
        return (self.lat0_deg + math.degrees(north_m / self._m_per_rad_north),
                self.lon0_deg + math.degrees(east_m / self._m_per_rad_east))
