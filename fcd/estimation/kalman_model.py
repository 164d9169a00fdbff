"""The Kalman filter's model: its state layout, A_k, B_k, Q_k per prediction, P_0 and the variance caps.

The linearization about hover (eq. 2.47, all twelve states of eq. 4.40) is
ZOH-discretized at the filter's period (:func:`zoh`), its process noise by Van
Loan (:func:`van_loan`); ``'imu'`` drives the translation by the accelerometer
with three bias states, ``'ins'`` also the rotation by the gyro
(:func:`gyro_driven_rotation`).  :func:`filter_model` builds what
:class:`fcd.estimation.kalman.KalmanFilter` runs, once, at construction (its
module docstring: "Prediction", "Process noise Q_k", "Robustness").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from fcd.estimation.kalman_config import KalmanConfig
from fcd.estimation.measurements import DPHI, DPSI, DTHETA, PHI, PSI, THETA
from fcd.models.linearization import linearize
from fcd.models.vehicle import VehicleParameters

__all__ = ["N_STATES", "N_IMU", "N_INS", "BIAS", "GBIAS", "FilterModel", "zoh", "van_loan", "gyro_driven_rotation",
           "filter_model", "state_count", "initial_covariance"]

#: States of eq. 2.30; 'imu' appends the accelerometer bias (3), 'ins' also the gyro bias (3).
N_STATES = 12
N_IMU = 15  #: states of 'imu'
N_INS = 18  #: states of 'ins'
BIAS = 12  #: first accelerometer bias index ('imu', 'ins')
GBIAS = 15  #: first gyro bias index ('ins'): of the gyro-derived (psi', theta', phi')


@dataclass(frozen=True)
class FilterModel:
    """The discretized model the compiled period runs (:mod:`fcd.estimation.kalman_kernels`).

    Attributes
    ----------
    a, b, q : ndarray
        A_k (n, n), B_k (n, nu), Q_k (n, n), C-contiguous; A_k's roundoff below
        1e-14 of its largest entry set to exact zeros.
    a_nnz, a_cols : ndarray of int64
        The count (n,) and the columns (n, n) of each row's non-zeros of A_k.
    rate_per_torque : ndarray, shape (3,)
        Per period, the rate each torque adds to its Euler rate (t_k / J) [rad/s per N m].
    """

    a: np.ndarray
    b: np.ndarray
    q: np.ndarray
    a_nnz: np.ndarray
    a_cols: np.ndarray
    rate_per_torque: np.ndarray


def zoh(a_c: np.ndarray, b_c: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of (A, B) over ``dt`` [s]: (A_k, B_k)."""
    n, m = b_c.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a_c
    big[:n, n:] = b_c
    e = scipy.linalg.expm(big * dt)
    return e[:n, :n], e[:n, n:]


def gyro_driven_rotation(a_d: np.ndarray, b_d: np.ndarray, q_d: np.ndarray, dt: float, gyro_sigma_rads: float,
                         bias_walk: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 'ins' model from the 'imu' one: the rotation driven by the gyro, three gyro bias states.

    Per axis, with the period's gyro as Euler rates w (inputs 7..9) and their bias b
    (states 15..17): angle <- angle + t_k (w - b), rate <- w - b, b <- b.  The torques
    no longer enter; the gyro's white noise (``gyro_sigma_rads`` on the period's
    mean) is the process noise of the rate and, through it, of the angle; the bias
    is a random walk.  The translation (rows of A, B and Q) is the 'imu' model's.
    """
    n = N_INS
    a = np.zeros((n, n))
    a[:N_IMU, :N_IMU] = a_d
    b = np.zeros((n, 10))
    b[:N_IMU, :7] = b_d
    q = np.zeros((n, n))
    q[:N_IMU, :N_IMU] = q_d
    var = gyro_sigma_rads ** 2
    for k, (angle, rate) in enumerate(((PSI, DPSI), (THETA, DTHETA), (PHI, DPHI))):
        bias = GBIAS + k
        a[angle, :] = a[rate, :] = 0.0
        b[angle, :] = b[rate, :] = 0.0
        a[angle, angle] = 1.0
        a[angle, bias] = -dt
        a[rate, bias] = -1.0
        a[bias, bias] = 1.0
        b[angle, 7 + k] = dt
        b[rate, 7 + k] = 1.0
        q[angle, :] = q[:, angle] = q[rate, :] = q[:, rate] = 0.0
        q[angle, angle] = dt * dt * var
        q[angle, rate] = q[rate, angle] = dt * var
        q[rate, rate] = var
        q[bias, bias] = bias_walk ** 2 * dt
    return a, b, q


def van_loan(a_c: np.ndarray, qc_diag: np.ndarray, dt: float) -> np.ndarray:
    """Q_k = int_0^dt e^{A s} Qc e^{A^T s} ds, exactly (Van Loan, 1978)."""
    n = a_c.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a_c
    big[:n, n:] = np.diag(qc_diag)
    big[n:, n:] = a_c.T
    e = scipy.linalg.expm(big * dt)
    q = e[n:, n:].T @ e[:n, n:]
    return 0.5 * (q + q.T)


def state_count(config: KalmanConfig) -> int:
    """The filter's number of states for ``config.prediction``: 12, 15 ('imu') or 18 ('ins')."""
    return {"imu": N_IMU, "ins": N_INS}.get(config.prediction, N_STATES)


def _inertial_model(a_c: np.ndarray, b_c: np.ndarray, cfg: KalmanConfig) -> tuple[np.ndarray, ...]:
    """'imu' (and 'ins') A_k, B_k, Q_k: the translation driven by the accelerometer less its bias."""
    dt = cfg.period_s
    # Translation: double integrators driven by the measured world acceleration
    # (inputs 4..6) less its bias (states 12..14, random walks); the model's
    # g-coupling and thrust column are replaced by it.
    m = N_IMU
    a_imu = np.zeros((m, m))
    a_imu[:N_STATES, :N_STATES] = a_c
    a_imu[[1, 3, 5], :] = 0.0
    a_imu[1, BIAS] = a_imu[3, BIAS + 1] = a_imu[5, BIAS + 2] = -1.0
    b_imu = np.zeros((m, 7))
    b_imu[:N_STATES, :4] = b_c
    b_imu[[1, 3, 5], :4] = 0.0
    b_imu[1, 4] = b_imu[3, 5] = b_imu[5, 6] = 1.0
    a_d, b_d = zoh(a_imu, b_imu, dt)
    qc = np.zeros(m)
    qc[[DPSI, DTHETA, DPHI]] = cfg.angular_accel_noise_rads2_per_rthz ** 2
    qc[[1, 3, 5]] = cfg.imu_accel_noise_mps2_per_rthz ** 2
    qc[BIAS:] = cfg.imu_accel_bias_random_walk_mps3_per_rthz ** 2
    q_d = van_loan(a_imu, qc, dt)
    if cfg.prediction == "ins":
        a_d, b_d, q_d = gyro_driven_rotation(a_d, b_d, q_d, dt, cfg.gyro_sigma_rads,
                                             cfg.ins_gyro_bias_random_walk_rads2_per_rthz)
    return np.ascontiguousarray(a_d), np.ascontiguousarray(b_d), np.ascontiguousarray(q_d)


def filter_model(vehicle: VehicleParameters, cfg: KalmanConfig) -> FilterModel:
    """The discretized model of ``cfg.prediction`` for ``vehicle`` at ``cfg.period_s``."""
    dt = cfg.period_s
    # The gnss mode's model, all twelve states (eq. 4.40), ZOH-discretized as the designs' is.
    linear = linearize(vehicle, cfg.model)
    a_c, b_c = linear.a, linear.b
    n = state_count(cfg)
    # Per period, the rate each torque adds to its Euler rate (B's diagonal: 1 / J).
    rate_per_torque = dt * np.array([b_c[DPSI, 1], b_c[DTHETA, 2], b_c[DPHI, 3]])
    if cfg.prediction == "thesis":
        qc = np.zeros(n)
        qc[[DPSI, DTHETA, DPHI]] = cfg.angular_accel_noise_rads2_per_rthz ** 2
        qc[[1, 3, 5]] = cfg.translational_accel_noise_mps2_per_rthz ** 2
        a_d, b_d = zoh(a_c, b_c, dt)
        a = np.ascontiguousarray(a_d, dtype=float)
        b = np.ascontiguousarray(b_d, dtype=float)
        q = np.ascontiguousarray(van_loan(a_c, qc, dt))
    else:
        a, b, q = _inertial_model(a_c, b_c, cfg)
    # Exact zeros of the discretized model (entries below 1e-14 of the largest are roundoff).
    a[np.abs(a) < 1e-14 * np.abs(a).max()] = 0.0
    a_nnz = np.zeros(n, dtype=np.int64)
    a_cols = np.zeros((n, n), dtype=np.int64)
    for i in range(n):
        cols = np.flatnonzero(a[i])
        a_nnz[i] = cols.size
        a_cols[i, :cols.size] = cols
    return FilterModel(a, b, q, a_nnz, a_cols, rate_per_torque)


def initial_covariance(cfg: KalmanConfig) -> tuple[np.ndarray, np.ndarray]:
    """(P_0, the variance caps) from the ``initial_*_sigma`` and ``variance_cap`` settings, per state."""
    inertial = cfg.prediction in ("imu", "ins")
    sig = [cfg.initial_position_sigma_m, cfg.initial_velocity_sigma_mps] * 3 \
        + [cfg.initial_angle_sigma_rad, cfg.initial_rate_sigma_rads] * 3
    cap = [cfg.variance_cap[0], cfg.variance_cap[1]] * 3 + [cfg.variance_cap[2], cfg.variance_cap[3]] * 3
    if inertial:
        sig += [cfg.imu_accel_bias_initial_sigma_mps2] * 3
        cap += [cfg.variance_cap[4]] * 3
    if cfg.prediction == "ins":
        sig += [cfg.ins_gyro_bias_initial_sigma_rads] * 3
        cap += [cfg.variance_cap[3]] * 3
    sig = np.array(sig)
    return np.diag(sig * sig), np.array(cap, dtype=float)
