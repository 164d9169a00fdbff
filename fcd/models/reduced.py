"""The per-mode reduced linear models of the thesis's chapter 4, ZOH-discretized.

=========== ===================================== ==================== =========
mode        states                                outputs              thesis
=========== ===================================== ==================== =========
stabilize   psi psi' theta theta' phi phi'         psi theta phi        eq. 4.31
althold     z z' + the six above                  z psi theta phi      eq. 4.36
gnss        all twelve (eq. 2.30)                 x y z psi theta phi  eq. 4.40
=========== ===================================== ==================== =========

All three keep the four inputs [T, tau_psi, tau_theta, tau_phi] (in stabilize the
thrust column of B is zero, as in eq. 4.31).  Each model is cut from the
linearization of the non-linear model (:func:`fcd.models.linearization.linearize`),
not typed in, and discretized with a zero-order hold at the thesis's t_k = 0.01 s.

Controllability and observability are reported by rank (the thesis's test, 4.1.2)
and by Gramians.  The models' double integrators put every pole on the imaginary
axis (continuous) or at z = 1 (discrete), so the infinite-horizon Gramians of
the Lyapunov equations do not exist; the finite-horizon discrete Gramians over
``GRAMIAN_HORIZON_S`` are used instead, and positive definiteness of those is the
equivalent check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fcd.models.linearization import INPUT_NAMES, STATE_NAMES, LinearModel, linearize
from fcd.models.vehicle import VehicleParameters

if TYPE_CHECKING:
    import control

__all__ = ["MODES", "SAMPLE_TIME_S", "GRAMIAN_HORIZON_S", "ModeModel", "reduced_model", "all_reduced_models"]

#: Thesis control period t_k [s] (chapter 4).
SAMPLE_TIME_S = 0.01
#: Horizon of the finite discrete Gramians [s].
GRAMIAN_HORIZON_S = 1.0

#: mode -> (state names kept, output names)
MODES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "stabilize": (STATE_NAMES[6:], ("psi", "theta", "phi")),
    "althold": (STATE_NAMES[4:], ("z", "psi", "theta", "phi")),
    "gnss": (STATE_NAMES, ("x", "y", "z", "psi", "theta", "phi")),
}


@dataclass(frozen=True)
class ModeModel:
    """One mode's linear model with its structural checks.

    Attributes
    ----------
    mode : str
    state_names, output_names : tuple of str
    state_index : tuple of int
        Positions of the kept states in the eq. 2.30 vector.
    continuous, discrete : control.StateSpace
        G(s) and its ZOH discretization G_k at ``sample_time_s``.
    controllability_rank, observability_rank : int
        Ranks of C_G and O_G of the continuous model (4.1.2).
    gramian_c_min_eig, gramian_o_min_eig : float
        Smallest eigenvalues of the finite-horizon discrete Gramians.
    """

    mode: str
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_index: tuple[int, ...]
    continuous: control.StateSpace
    discrete: control.StateSpace
    sample_time_s: float
    controllability_rank: int
    observability_rank: int
    gramian_c_min_eig: float
    gramian_o_min_eig: float

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def controllable(self) -> bool:
        return self.controllability_rank == self.n_states and self.gramian_c_min_eig > 0.0

    @property
    def observable(self) -> bool:
        return self.observability_rank == self.n_states and self.gramian_o_min_eig > 0.0

    def report(self) -> dict:
        """The checks as plain numbers (for ``--json`` output and docs)."""
        return {
            "mode": self.mode,
            "states": list(self.state_names),
            "outputs": list(self.output_names),
            "controllability_rank": self.controllability_rank,
            "observability_rank": self.observability_rank,
            "gramian_c_min_eig": self.gramian_c_min_eig,
            "gramian_o_min_eig": self.gramian_o_min_eig,
            "controllable": self.controllable,
            "observable": self.observable,
        }


def _finite_gramians(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    n = ad.shape[0]
    wc = np.zeros((n, n))
    wo = np.zeros((n, n))
    ak = np.eye(n)
    for _ in range(steps):
        akb = ak @ bd
        cak = cd @ ak
        wc += akb @ akb.T
        wo += cak.T @ cak
        ak = ad @ ak
    return wc, wo


def reduced_model(mode: str, vehicle: VehicleParameters | None = None, model: str = "newton-euler",
                  sample_time_s: float = SAMPLE_TIME_S, linear: LinearModel | None = None) -> ModeModel:
    """Build one mode's model from the linearization of the non-linear model.

    Parameters
    ----------
    mode : {'stabilize', 'althold', 'gnss'}
    vehicle : VehicleParameters, optional
        Default: the thesis's prototype.
    model : str
        Non-linear model to linearize (when ``linear`` is not given).
    sample_time_s : float
        ZOH discretization period [s].
    linear : LinearModel, optional
        A linearization to reuse.

    Raises
    ------
    ValueError
        If ``mode`` is not one of :data:`MODES`.

    Examples
    --------
    >>> m = reduced_model("althold")
    >>> m.discrete.nstates, m.controllability_rank, m.observability_rank
    (8, 8, 8)
    """
    import control  # here, not at the top: the flight core imports this module's tables, never the designs

    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: one of {', '.join(MODES)}")
    vehicle = vehicle or VehicleParameters()
    lin = linear or linearize(vehicle, model)
    names, outputs = MODES[mode]
    idx = [STATE_NAMES.index(n) for n in names]
    a = lin.a[np.ix_(idx, idx)]
    b = lin.b[idx, :]
    c = np.zeros((len(outputs), len(idx)))
    for row, out in enumerate(outputs):
        c[row, names.index(out)] = 1.0
    d = np.zeros((len(outputs), len(INPUT_NAMES)))
    sys_c = control.ss(a, b, c, d, states=list(names), inputs=list(INPUT_NAMES), outputs=list(outputs))
    sys_d = control.c2d(sys_c, sample_time_s, method="zoh")
    n = len(idx)
    rank_c = int(np.linalg.matrix_rank(control.ctrb(a, b)))
    rank_o = int(np.linalg.matrix_rank(control.obsv(a, c)))
    steps = max(n, int(round(GRAMIAN_HORIZON_S / sample_time_s)))
    wc, wo = _finite_gramians(np.asarray(sys_d.A), np.asarray(sys_d.B), np.asarray(sys_d.C), steps)
    return ModeModel(
        mode=mode, state_names=names, output_names=outputs, state_index=tuple(idx),
        continuous=sys_c, discrete=sys_d, sample_time_s=sample_time_s,
        controllability_rank=rank_c, observability_rank=rank_o,
        gramian_c_min_eig=float(np.linalg.eigvalsh(wc).min()),
        gramian_o_min_eig=float(np.linalg.eigvalsh(wo).min()),
    )


def all_reduced_models(vehicle: VehicleParameters | None = None, model: str = "newton-euler",
                       sample_time_s: float = SAMPLE_TIME_S) -> dict[str, ModeModel]:
    """The three modes' models from one linearization."""
    vehicle = vehicle or VehicleParameters()
    lin = linearize(vehicle, model)
    return {mode: reduced_model(mode, vehicle, sample_time_s=sample_time_s, linear=lin) for mode in MODES}
