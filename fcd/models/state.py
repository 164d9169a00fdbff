"""The thesis's state vector (eq. 2.30): its order, stated once.

Position in ENU [m], then heading, pitch and roll [rad], each followed by its
time derivative ("d" marks one): ``x = (x, dx, y, dy, z, dz, psi, dpsi, theta,
dtheta, phi, dphi)``.  The indices below and :data:`STATE_NAMES` are the same
order; every module that indexes the state imports them from here.

Examples
--------
>>> STATE_NAMES[Z], STATE_NAMES[DPHI]
('z', 'dphi')
>>> all(globals()[name.upper()] == i for i, name in enumerate(STATE_NAMES))
True
"""

from __future__ import annotations

__all__ = ["STATE_NAMES", "X", "DX", "Y", "DY", "Z", "DZ", "PSI", "DPSI", "THETA", "DTHETA", "PHI", "DPHI"]

#: Eq. 2.30: the names of the state vector's entries, in order.
STATE_NAMES = ("x", "dx", "y", "dy", "z", "dz", "psi", "dpsi", "theta", "dtheta", "phi", "dphi")
#: Their indices, each named as its entry in capitals.
X, DX, Y, DY, Z, DZ, PSI, DPSI, THETA, DTHETA, PHI, DPHI = range(len(STATE_NAMES))
