"""The common form of a designed controller and the checks every design must pass.

Every controller, LQI or H-infinity, is delivered as a discrete linear system at the
mode's sample time

    x_c[k+1] = A_c x_c[k] + B_c v[k]
    du[k]    = C_c x_c[k] + D_c v[k]

whose input ``v = [e; x_hat]`` stacks the tracking error e = r - y (n_y, the mode's
outputs, eq. 4.20) over the mode's state estimate x_hat (n_x, the mode's states in
eq. 2.30 order), and whose output du is the deviation from the equilibrium input
u_bar = [m g, 0, 0, 0] (eq. 2.43).  An LQI uses both parts of v (its state is the
integral of e, eq. 4.20-4.24); the thesis's H-infinity controller uses only e
(Fig. 4.3), our tuned ones also read rates and angles from x_hat.
An optional reference feedforward ``F_c`` adds F_c x_ref, where x_ref is the
reference *state* (the outputs' references and, where the reference moves, their
rates): it shapes the response to references without moving a closed-loop pole.
An optional reference lead ``tau`` (one per output) makes the controller follow
r + tau r' instead of r, where r' is the rate entry of x_ref ("d" + the output's
name): a first-order prediction of where a moving reference will be, from the
reference's own rate, so that a step of r (or of the estimate) gets no lead.

A design is accepted only if the loop it closes around the mode's discrete model
has every pole strictly inside the unit circle (:func:`closed_loop_poles`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fcd.models.reduced import ModeModel

__all__ = ["DesignError", "ControllerDesign", "closed_loop_matrix", "closed_loop_poles", "check_design"]

CONTROLLERS = ("lqi", "hinf")


class DesignError(RuntimeError):
    """A controller design failed; the message names the mode, controller and reason."""

    def __init__(self, mode: str, controller: str, reason: str) -> None:
        self.mode, self.controller, self.reason = mode, controller, reason
        super().__init__(f"{controller} design for {mode} failed: {reason}")

    def __reduce__(self):
        # Rebuilt from its three parts: it crosses from the design process (fcd.control.design_process).
        return type(self), (self.mode, self.controller, self.reason)


@dataclass(frozen=True)
class ControllerDesign:
    """A designed controller in the common discrete form (module docstring).

    Attributes
    ----------
    mode, controller : str
        ``stabilize`` / ``althold`` / ``gnss`` and ``lqi`` / ``hinf``.
    a_c, b_c, c_c, d_c : ndarray
        The controller's matrices; ``b_c`` and ``d_c`` have n_y + n_x columns.
    sample_time_s : float
    state_names, output_names : tuple of str
        The mode's states and outputs (the layout of v).
    report : dict
        What the design found: gamma, orders, Hankel singular values, gains...
        JSON-serialisable numbers only.
    f_c : ndarray, optional
        Reference feedforward (4, n_x); zero when absent.
    integration_band : ndarray, optional
        Per output (n_y): the controller state advances with an error entry only
        while its size is below the band (integral separation); infinite when absent.
    reference_lead_s : ndarray, optional
        Per output (n_y): tau [s]; the controller sees e = r + tau r' - y (module
        docstring); zero when absent.
    """

    mode: str
    controller: str
    a_c: np.ndarray
    b_c: np.ndarray
    c_c: np.ndarray
    d_c: np.ndarray
    sample_time_s: float
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    report: dict = field(default_factory=dict)
    f_c: np.ndarray | None = None
    integration_band: np.ndarray | None = None
    reference_lead_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.f_c is None:
            object.__setattr__(self, "f_c", np.zeros((self.d_c.shape[0], len(self.state_names))))
        if self.integration_band is None:
            object.__setattr__(self, "integration_band", np.full(len(self.output_names), np.inf))
        if self.reference_lead_s is None:
            object.__setattr__(self, "reference_lead_s", np.zeros(len(self.output_names)))

    @property
    def order(self) -> int:
        """Number of controller states."""
        return self.a_c.shape[0]

    def arrays(self) -> dict[str, np.ndarray]:
        return {"a_c": self.a_c, "b_c": self.b_c, "c_c": self.c_c, "d_c": self.d_c, "f_c": self.f_c,
                "integration_band": self.integration_band, "reference_lead_s": self.reference_lead_s}


def feedback_matrix(design: ControllerDesign, a: np.ndarray, b: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """State matrix of a discrete plant x+ = a x + b u in feedback with the controller (r = 0).

    The controller sees v = ``seen`` x; the loop's state is [x; x_c].
    """
    top = np.hstack([a + b @ design.d_c @ seen, b @ design.c_c])
    bottom = np.hstack([design.b_c @ seen, design.a_c])
    return np.vstack([top, bottom])


def closed_loop_matrix(design: ControllerDesign, model: ModeModel) -> np.ndarray:
    """State matrix of the mode's discrete model in feedback with the controller (r = 0).

    With r = 0 the controller sees v = V x, V = [-C; I] (:func:`feedback_matrix`).
    """
    a, b, c = (np.asarray(m) for m in (model.discrete.A, model.discrete.B, model.discrete.C))
    return feedback_matrix(design, a, b, np.vstack([-c, np.eye(a.shape[0])]))


def closed_loop_poles(design: ControllerDesign, model: ModeModel) -> np.ndarray:
    """Eigenvalues of :func:`closed_loop_matrix`, sorted by decreasing magnitude."""
    poles = np.linalg.eigvals(closed_loop_matrix(design, model))
    return poles[np.argsort(-np.abs(poles))]


def check_design(design: ControllerDesign, model: ModeModel, margin: float = 1e-9) -> np.ndarray:
    """Raise :class:`DesignError` unless the design is well formed and the loop stable.

    Returns the closed-loop poles.
    """
    n_x, n_y = model.n_states, len(model.output_names)
    n_c = design.a_c.shape[0]
    shapes = {"a_c": (n_c, n_c), "b_c": (n_c, n_y + n_x), "c_c": (4, n_c), "d_c": (4, n_y + n_x),
              "f_c": (4, n_x), "reference_lead_s": (n_y,)}
    for name, shape in shapes.items():
        matrix = getattr(design, name)
        if matrix.shape != shape:
            raise DesignError(design.mode, design.controller, f"{name} has shape {matrix.shape}, expected {shape}")
        if not np.all(np.isfinite(matrix)):
            raise DesignError(design.mode, design.controller, f"{name} is not finite")
    poles = closed_loop_poles(design, model)
    radius = float(np.abs(poles).max())
    if radius >= 1.0 - margin:
        raise DesignError(design.mode, design.controller,
                          f"closed loop unstable: largest pole magnitude {radius:.9f} >= 1")
    return poles
