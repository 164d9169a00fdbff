"""What both H-infinity designs share: SLICOT's SB10AD, its rank conditions, the norm, the reduction.

The thesis's mixed-sensitivity design (:mod:`fcd.control.hinf_mixed_sensitivity`)
and the tuned two-degree-of-freedom one (:mod:`fcd.control.hinf_two_dof`) pose
different generalized plants and solve them with the same tools: :func:`sb10ad`
(through slycot), whose rank conditions :func:`synthesis_conditions` tests first
as SLICOT does, the normalized re-synthesis of eq. 4.34
(:func:`normalized_synthesis`), the H-infinity norm evaluated independently of the
solver (:func:`hinf_norm`), the HSV rule of the reduction (:func:`split_hankel`),
all with SLICOT's BLAS on one thread (:func:`single_threaded_blas`).  Their
procedures, and why each tolerance is what it is, are in those modules' docstrings.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from pathlib import Path

import control
import numpy as np
import slycot
from scipy.optimize import minimize_scalar
from slycot.exceptions import SlycotError

__all__ = [
    "DISCRETIZATION", "WEIGHTED_OUTPUTS", "THESIS_ORDERS", "THESIS_GAMMAS", "GAMMA_RTOL", "RANK_RTOL",
    "D_RANK_RTOL", "hinf_norm", "sb10ad", "slycot_reason", "synthesis_conditions", "normalized_synthesis",
    "split_hankel", "single_threaded_blas",
]

#: How the reduced controller is discretized (``control.c2d`` method).
DISCRETIZATION = "tustin"
#: Outputs whose sensitivity W_s weights; GNSS: see :mod:`fcd.control.hinf_mixed_sensitivity`.
WEIGHTED_OUTPUTS: dict[str, tuple[str, ...]] = {
    "stabilize": ("psi", "theta", "phi"),
    "althold": ("z", "psi", "theta", "phi"),
    "gnss": ("x", "y", "z", "psi"),
}
#: Thesis 4.3: H-infinity controller order, full -> reduced.
THESIS_ORDERS: dict[str, tuple[int, int]] = {"stabilize": (13, 12), "althold": (16, 13), "gnss": (20, 16)}
#: Thesis 4.3: gamma of the first synthesis -> after normalization (eq. 4.33-4.34, 4.38, 4.42).
THESIS_GAMMAS: dict[str, tuple[float, float]] = {
    "stabilize": (0.0150, 0.8542), "althold": (0.5976, 0.9939), "gnss": (0.5976, 0.999)}
#: Relative accuracy of the bisection for the optimal gamma of the two-degree-of-freedom problem;
#: also how close to the do-nothing bound 1 / M_s a first gamma may come (thesis's problem).
GAMMA_RTOL = 1e-3
#: SB10AD's tolerances for its rank conditions, on the ratio of a matrix's extreme singular
#: values: LAPACK's relative machine precision for [A B2; C1 D12] and [A B1; C2 D21] at omega = 0,
#: its square root for D12 and D21 (the routine's documentation, errors 1-4).
RANK_RTOL = float(np.finfo(float).eps) / 2.0
D_RANK_RTOL = float(np.sqrt(RANK_RTOL))


def hinf_norm(system: control.StateSpace, points_per_decade: int = 40) -> float:
    """H-infinity norm of a stable continuous system by a refined frequency sweep.

    The largest singular value is evaluated at DC, on a log grid spanning the system's
    pole magnitudes (plus the poles' own frequencies), and refined around the three
    highest grid peaks; ``inf`` if the system is not stable.  A sweep is a lower bound,
    made tight by the refinement.  SLICOT's ``AB13DD`` (``control.norm(.., 'inf')``)
    is not used: on these loops, whose poles span 1e-4 to 1e7 rad/s, it returned 0.715
    for a closed loop whose gain is 0.5930 at every frequency.
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    if a.shape[0] == 0:
        return float(np.linalg.svd(d, compute_uv=False)[0])
    poles = np.linalg.eigvals(a)
    if np.any(poles.real >= 0):
        return float("inf")
    eye = np.eye(a.shape[0])

    def gain(omega: float) -> float:
        return float(np.linalg.svd(c @ np.linalg.solve(1j * omega * eye - a, b) + d, compute_uv=False)[0])

    mags = np.abs(poles)
    lo, hi = np.log10(mags.min()) - 2, np.log10(mags.max()) + 2
    grid = np.unique(np.concatenate([np.logspace(lo, hi, int((hi - lo) * points_per_decade) + 1),
                                     np.abs(poles.imag[poles.imag > 0]), mags]))
    values = np.array([gain(w) for w in grid])
    best = max(gain(0.0), float(values.max()))
    for i in np.argsort(values)[-3:]:
        left, right = np.log10(grid[max(i - 1, 0)]), np.log10(grid[min(i + 1, len(grid) - 1)])
        if right > left:
            found = minimize_scalar(lambda x: -gain(10.0 ** x), bounds=(left, right), method="bounded",
                                    options={"xatol": 1e-6})
            best = max(best, -float(found.fun))
    return best


def sb10ad(plant: control.StateSpace, n_meas: int, n_con: int, gamma: float, job: int):
    """SB10AD on ``plant``: (gamma, K); job 1 bisects down from ``gamma``, job 4 designs at it."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    out = slycot.sb10ad(a.shape[0], b.shape[1], c.shape[0], n_con, n_meas, gamma, a, b, c, d, job=job)
    return float(out[0]), control.ss(out[1], out[2], out[3], out[4])


def slycot_reason(exc: Exception) -> str:
    """A slycot error's message on one line (for a DesignError's reason)."""
    return " ".join(str(exc).replace("::", " ").split())


def synthesis_conditions(plant: control.StateSpace, n_meas: int, n_con: int) -> str | None:
    """Why SB10AD cannot pose ``plant``, or ``None``: its rank conditions, tested as it tests them.

    With inputs [w; u] (the last ``n_con`` are u) and outputs [z; v] (the last
    ``n_meas`` are v), SB10AD requires D12 (z from u) of full column rank and D21
    (v from w) of full row rank, to :data:`D_RANK_RTOL`, and the matrices
    [A B2; C1 D12] of full column rank and [A B1; C2 D21] of full row rank at
    omega = 0, to :data:`RANK_RTOL`, each judged by the ratio of the matrix's
    smallest relevant singular value to its largest (SLICOT ``SB10PD``, errors 1-4).

    Examples
    --------
    >>> from fcd.control.hinf_mixed_sensitivity import mixed_sensitivity_plant
    >>> from fcd.control.weights import THESIS_HINF
    >>> from fcd.models.reduced import reduced_model
    >>> m = reduced_model("stabilize")
    >>> a, b, c = m.continuous.A, m.continuous.B[:, 1:], m.continuous.C
    >>> unshifted = mixed_sensitivity_plant(a, b, c, THESIS_HINF["stabilize"], [0, 1, 2])
    >>> synthesis_conditions(unshifted, 3, 3).split(":")[0]
    '[A B1; C2 D21] at omega = 0 has not full row rank'
    >>> shifted = mixed_sensitivity_plant(a - 1e-4 * np.eye(6), b, c, THESIS_HINF["stabilize"], [0, 1, 2])
    >>> synthesis_conditions(shifted, 3, 3) is None
    True
    """
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (plant.A, plant.B, plant.C, plant.D))
    n_w, n_z = b.shape[1] - n_con, c.shape[0] - n_meas
    b_w, b_u, c_z, c_v = b[:, :n_w], b[:, n_w:], c[:n_z], c[n_z:]
    d_zu, d_vw = d[:n_z, n_w:], d[n_z:, :n_w]
    tests = (("D12", d_zu, "column", D_RANK_RTOL), ("D21", d_vw, "row", D_RANK_RTOL),
             ("[A B2; C1 D12] at omega = 0", np.block([[a, b_u], [c_z, d_zu]]), "column", RANK_RTOL),
             ("[A B1; C2 D21] at omega = 0", np.block([[a, b_w], [c_v, d_vw]]), "row", RANK_RTOL))
    for name, matrix, kind, tolerance in tests:
        needed = matrix.shape[1] if kind == "column" else matrix.shape[0]
        values = np.linalg.svd(matrix, compute_uv=False) if matrix.size else np.zeros(0)
        ratio = (float(values[needed - 1] / values[0]) if len(values) >= needed and values[0] > 0.0 else 0.0)
        if ratio <= tolerance:
            return f"{name} has not full {kind} rank: singular value ratio {ratio:.2g} <= {tolerance:.2g}"
    return None


def normalized_synthesis(make_plant, divisor: float, n_meas: int, n_con: int, fail):
    """Eq. 4.34: the weights divided by ``divisor``, the central controller at gamma = 1, checked.

    Returns the normalized plant, the controller and the norm the controller achieves on it.
    """
    plant = make_plant(divisor)
    try:
        _, controller = sb10ad(plant, n_meas, n_con, 1.0, job=4)
    except SlycotError as exc:
        raise fail(f"re-synthesis with the weights normalized by {divisor:.6g} failed: {slycot_reason(exc)}") from exc
    gamma = hinf_norm(plant.lft(controller))
    if not gamma < 1.0:
        raise fail(f"gamma = {gamma:.6g} >= 1 after normalizing the weights by {divisor:.6g}")
    return plant, controller, gamma


def split_hankel(k: control.StateSpace, tolerance: float, slow_rads: float) -> tuple[int, list[float], int]:
    """The HSV rule on K's modes faster than ``slow_rads``: (order, their HSVs, slow modes kept)."""
    a, b, c = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C))
    n = a.shape[0]
    # nr=None: SLICOT picks the minimal order itself, so a non-minimal K does not warn.
    *_, n_fast, hsv = slycot.ab09md("C", "B", "N", n, b.shape[1], c.shape[0], a, b, c, alpha=-slow_rads)
    hsv = np.asarray(hsv[:n_fast], dtype=float)
    keep = n_fast
    while keep > 0 and 2.0 * hsv[keep - 1:].sum() <= tolerance * hsv[0]:
        keep -= 1
    return keep + n - n_fast, hsv.tolist(), n - n_fast


@functools.lru_cache(maxsize=1)
def _slycot_blas():
    """The OpenBLAS that slycot's wheel bundles (``None`` where there is none to find)."""
    folder = Path(slycot.__file__).resolve().parent.parent / "slycot.libs"
    for path in sorted(folder.glob("libscipy_openblas*")):
        try:
            library = ctypes.CDLL(str(path))
        except OSError:
            continue
        if hasattr(library, "scipy_openblas_set_num_threads") and hasattr(library, "scipy_openblas_get_num_threads"):
            return library
    return None


@contextlib.contextmanager
def single_threaded_blas():
    """Run SLICOT's BLAS on one thread for the duration, then restore its thread count.

    The matrices here have at most about 60 rows; BLAS threads gain nothing on them,
    and on a machine whose cores are busy they spin: one 30-state ``SB10AD`` call
    took 1.5 s instead of 10 ms.  One thread also makes the sums' order, hence the
    designs, independent of the machine's core count.
    """
    library = _slycot_blas()
    if library is None:
        yield
        return
    before = library.scipy_openblas_get_num_threads()
    library.scipy_openblas_set_num_threads(1)
    try:
        yield
    finally:
        library.scipy_openblas_set_num_threads(before)
