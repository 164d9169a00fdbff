"""The Kalman filter's compiled numerics: one period's prediction, gate, update and health check.

:class:`fcd.estimation.kalman.KalmanFilter` calls :func:`step_kernel` once per
step on its preallocated arrays and :func:`fill_output` when it changed the
state afterwards; everything else here is a callee, compiled into them
(:mod:`fcd.kernels`).  The stages follow the module docstring of
:mod:`fcd.estimation.kalman`: :func:`predict_input` and :func:`propagate`
(eq. 4.47-4.48), :func:`gyro_rows` (``'imu'``), :func:`gate` ("Innovation gate"),
:func:`accepted_rows` and :func:`update` (eq. 4.49-4.50, the Joseph form),
:func:`health` ("Robustness").  The step kernel also checks ``du``, keeps the
last healthy state and accepted measurements, and fills the buffer behind the
Estimate's arrays.

Cost: the numerics exploit the sparsity of A_k (the model is four small
decoupled blocks; ``a_nnz`` and ``a_cols`` list each row's non-zeros).  Measured
on the development VM with the 'thesis-phone' stream at 100 Hz (4 accel, 2 gyro,
1 attitude, a baro every 10th and a GNSS fix every 100th period): a filter step's
median is about 11.5 us ('thesis') and 18 us ('imu'), p99 25-60 us (interpreter
and VM jitter); the kernel alone is about 5 us, where the same numerics in
generic numpy cost about 40 us.  Compiled on first use (cached on disk by numba).
"""

from __future__ import annotations

import math

import numpy as np

from fcd.estimation.measurements import thesis_euler_rates, world_acceleration
from fcd.kernels import kernel

__all__ = [
    "IN_DU", "IN_HAVE_ACCEL", "IN_ACCEL", "IN_HAVE_GYRO", "IN_GYRO", "IN_GYRO_VAR", "IN_G", "IN_MASS", "IN_IMU",
    "IN_INS", "IN_RATE_PER_TORQUE", "IN_SIZE", "OK", "STATE_NOT_FINITE", "COV_NOT_FINITE", "COV_NOT_PD",
    "kernel_inputs", "cholesky", "forward", "backward", "health", "cap_variances", "predict_input", "propagate",
    "gyro_rows", "gate", "accepted_rows", "update", "period_kernel", "step_kernel", "fill_output",
]

# Layout of the kernels' float input vector ``inp``.
IN_DU = 0  #: 4 values: the step's input deviation du
IN_HAVE_ACCEL = 4  #: 1.0 when an accelerometer mean is in IN_ACCEL
IN_ACCEL = 5  #: 3 values: the period's mean specific force (FLU) [m/s^2]
IN_HAVE_GYRO = 8  #: 1.0 when a gyro reading is in IN_GYRO
IN_GYRO = 9  #: 3 values: the gyro's body rates (FLU) [rad/s]
IN_GYRO_VAR = 12  #: the gyro-derived Euler rates' variance [rad^2/s^2]
IN_G = 13  #: gravity [m/s^2]
IN_MASS = 14  #: mass [kg]
IN_IMU = 15  #: 1.0 in 'imu'
IN_INS = 16  #: 1.0 in 'ins'
IN_RATE_PER_TORQUE = 17  #: 3 values: t_k / J of (psi', theta', phi') per (tau_psi, tau_theta, tau_phi)
IN_SIZE = 20  #: the vector's length

# Health codes; 0 is healthy.
OK, STATE_NOT_FINITE, COV_NOT_FINITE, COV_NOT_PD = range(4)


def kernel_inputs(prediction: str, gravity_mps2: float, mass_kg: float, rate_per_torque, gyro_var: float) -> np.ndarray:
    """A new input vector ``inp`` with the step-invariant entries set; du and the sensors' are the step's.

    Parameters
    ----------
    prediction : {'thesis', 'imu', 'ins'}
    gravity_mps2, mass_kg : float
        The model's g [m/s^2] and m [kg].
    rate_per_torque : array_like of 3 float
        t_k / J of (psi', theta', phi') per (tau_psi, tau_theta, tau_phi) [rad/s per N m].
    gyro_var : float
        Variance of the gyro-derived Euler rates [rad^2/s^2].
    """
    inp = np.zeros(IN_SIZE)
    inp[IN_G] = gravity_mps2
    inp[IN_MASS] = mass_kg
    inp[IN_IMU] = 1.0 if prediction == "imu" else 0.0
    inp[IN_INS] = 1.0 if prediction == "ins" else 0.0
    inp[IN_RATE_PER_TORQUE:IN_RATE_PER_TORQUE + 3] = rate_per_torque
    inp[IN_GYRO_VAR] = gyro_var
    return inp


@kernel
def cholesky(a, n):
    """Lower Cholesky factor of a[:n, :n] in place; False if not positive definite (or NaN)."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    return True


@kernel
def forward(lo, n, b):
    """Solve L y = b in place (L = lo[:n, :n] lower)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= lo[i, k] * b[k]
        b[i] = s / lo[i, i]


@kernel
def backward(lo, n, b):
    """Solve L^T y = b in place."""
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= lo[k, i] * b[k]
        b[i] = s / lo[i, i]


@kernel
def health(x, p, work):
    """0 if x is finite and P finite and positive definite, else the failure code."""
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return 1
    for i in range(n):
        for j in range(n):
            v = p[i, j]
            if not math.isfinite(v):
                return 2
            work[i, j] = v
    if not cholesky(work, n):
        return 3
    return 0


@kernel
def cap_variances(p, cap):
    """Scale a row and column of P so that its variance stays <= cap (correlations kept)."""
    n = p.shape[0]
    for i in range(n):
        v = p[i, i]
        if v > cap[i]:
            s = math.sqrt(cap[i] / v)
            for j in range(n):
                p[i, j] *= s
                p[j, i] *= s


@kernel(inline="always")
def predict_input(inp, x, v):
    """One predicted period's input vector v beyond du (v[:4], set by the caller).

    'imu' and 'ins': v[4:7], the world acceleration from the period's mean specific
    force at the estimated attitude; 'ins': v[7:10], the rotation's input (the gyro as
    Euler rates).  'thesis' reads du alone.
    """
    imu = inp[IN_IMU] > 0.5
    ins = inp[IN_INS] > 0.5
    gravity, mass = inp[IN_G], inp[IN_MASS]
    if imu or ins:
        if inp[IN_HAVE_ACCEL] > 0.5:
            ax, ay, az = world_acceleration(inp[5], inp[6], inp[7], x[6], x[8], x[10], gravity)
            v[4], v[5], v[6] = ax, ay, az
        else:
            # No accelerometer this period: the model's translational input, plus the
            # bias estimate that the model (x'' = a - b) will take off again.
            v[4] = gravity * x[8] + x[12]
            v[5] = gravity * x[10] + x[13]
            v[6] = inp[0] / mass + x[14]
    if ins:
        # The rotation's input: the period's gyro as Euler rates at the predicted attitude,
        # which the model (x' = v - b) takes its bias off again.
        dpsi = dtheta = dphi = math.nan
        if inp[IN_HAVE_GYRO] > 0.5:
            dpsi, dtheta, dphi = thesis_euler_rates(inp[9], inp[10], inp[11], x[8], x[10])
        if not (math.isfinite(dpsi) and math.isfinite(dtheta) and math.isfinite(dphi)):
            # No gyro (or Euler rates that do not exist, theta near +-pi/2): the model's
            # rates, advanced by the torques, plus the bias the model takes off again.
            dpsi = x[7] + x[15] + inp[17] * inp[1]
            dtheta = x[9] + x[16] + inp[18] * inp[2]
            dphi = x[11] + x[17] + inp[19] * inp[3]
        v[7], v[8], v[9] = dpsi, dtheta, dphi


@kernel(inline="always")
def propagate(a, a_nnz, a_cols, b, q, cap, x, p, v, xn, ap):
    """One period of eq. 4.47-4.48: x <- A x + B v, P <- A P A^T + Q, variances capped; xn, ap scratch."""
    n = x.shape[0]
    nu = b.shape[1]
    for i in range(n):
        s = 0.0
        for nz in range(a_nnz[i]):
            k = a_cols[i, nz]
            s += a[i, k] * x[k]
        for j in range(nu):
            s += b[i, j] * v[j]
        xn[i] = s
    for i in range(n):
        x[i] = xn[i]
    # A P A^T over A's non-zeros only: the model is four small decoupled blocks
    # (x-theta, y-phi, z, psi), 26 of 144 entries in 'thesis'.
    for i in range(n):
        for j in range(n):
            s = 0.0
            for nz in range(a_nnz[i]):
                k = a_cols[i, nz]
                s += a[i, k] * p[k, j]
            ap[i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for nz in range(a_nnz[j]):
                k = a_cols[j, nz]
                s += ap[i, k] * a[j, k]
            s += 0.5 * (q[i, j] + q[j, i])
            p[i, j] = s
            p[j, i] = s
    cap_variances(p, cap)


@kernel(inline="always")
def gyro_rows(inp, x, idx, zm, rv, grp, n_rows):
    """'imu': append the gyro's rows, its Euler rates at the predicted attitude; the new row count."""
    dpsi, dtheta, dphi = thesis_euler_rates(inp[9], inp[10], inp[11], x[8], x[10])
    # Near theta = +-pi/2 the Euler rates do not exist: no gyro rows then.
    if math.isfinite(dpsi) and math.isfinite(dtheta) and math.isfinite(dphi):
        idx[n_rows], idx[n_rows + 1], idx[n_rows + 2] = 7, 9, 11
        zm[n_rows], zm[n_rows + 1], zm[n_rows + 2] = dpsi, dtheta, dphi
        for k in range(3):
            rv[n_rows + k] = inp[IN_GYRO_VAR]
            grp[n_rows + k] = 3
        n_rows += 3
    return n_rows


@kernel(inline="always")
def gate(x, p, n_rows, idx, zm, rv, grp, gate_by_dof, grp_status, grp_nis, innov, s_mat, y):
    """Innovations into ``innov`` (psi's wrapped to [-pi, pi)), then each group's NIS against the gate.

    All groups are gated against the same predicted P; ``grp_status[g]`` becomes 1
    (accepted) or 2 (rejected), ``grp_nis[g]`` its NIS.  s_mat and y are scratch.
    """
    for r in range(n_rows):
        e = zm[r] - x[idx[r]]
        if idx[r] == 6:
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        innov[r] = e
    r = 0
    while r < n_rows:
        g = grp[r]
        start = r
        while r < n_rows and grp[r] == g:
            r += 1
        m = r - start
        for i in range(m):
            for j in range(m):
                s_mat[i, j] = p[idx[start + i], idx[start + j]]
            s_mat[i, i] += rv[start + i]
            y[i] = innov[start + i]
        if not cholesky(s_mat, m):
            grp_status[g] = 2
            grp_nis[g] = math.inf
            continue
        forward(s_mat, m, y)
        nis = 0.0
        for i in range(m):
            nis += y[i] * y[i]
        grp_nis[g] = nis
        grp_status[g] = 1 if nis <= gate_by_dof[m] else 2


@kernel(inline="always")
def accepted_rows(n_rows, idx, rv, grp, grp_status, innov, h_idx, h_nu, h_rv):
    """H and R of this period: the accepted groups' rows into h_idx, h_nu, h_rv; their count."""
    m = 0
    for r in range(n_rows):
        if grp_status[grp[r]] == 1:
            h_idx[m] = idx[r]
            h_nu[m] = innov[r]
            h_rv[m] = rv[r]
            m += 1
    return m


@kernel(inline="always")
def update(x, p, m, h_idx, h_nu, h_rv, w, y):
    """Eq. 4.49-4.50 with the m accepted rows, covariance in Joseph form; False if S is not PD.

    w : (5, n, n) scratch (w[1] is left alone for the health check); y : (n,) scratch.
    """
    n = x.shape[0]
    s_mat = w[2]
    for i in range(m):
        for j in range(m):
            s_mat[i, j] = p[int(h_idx[i]), int(h_idx[j])]
        s_mat[i, i] += h_rv[i]
    if not cholesky(s_mat, m):
        return False
    # K = P H^T S^-1 (eq. 4.49), row by row: S k_i = (H P)_i
    kg = w[3]
    for i in range(n):
        for j in range(m):
            y[j] = p[int(h_idx[j]), i]
        forward(s_mat, m, y)
        backward(s_mat, m, y)
        for j in range(m):
            kg[i, j] = y[j]
    # x += K nu (eq. 4.50)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += kg[i, j] * h_nu[j]
        x[i] += s
    # Joseph form: M = (I - K H) P; P = M (I - K H)^T + K R K^T
    mm = w[0]
    for i in range(n):
        for j in range(n):
            s = p[i, j]
            for k in range(m):
                s -= kg[i, k] * p[int(h_idx[k]), j]
            mm[i, j] = s
    for i in range(n):
        for j in range(n):
            s = mm[i, j]
            for k in range(m):
                s += kg[j, k] * (h_rv[k] * kg[i, k] - mm[i, int(h_idx[k])])
            w[4, i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = 0.5 * (w[4, i, j] + w[4, j, i])
            p[i, j] = s
            p[j, i] = s
    return True


@kernel
def period_kernel(a, a_nnz, a_cols, b, q, cap, x, p, inp, n_predict, n_rows, idx, zm, rv, grp, gate_by_dof,
                  grp_status, grp_nis, w, vec):
    """One filter period's numerics in place.  Returns 0 (healthy) or a failure code (1, 2, 3).

    n is 12 ('thesis'), 15 ('imu': + the accelerometer bias) or 18 ('ins': + the gyro bias).
    a, b, q : A_k (n, n), B_k (n, nu), Q_k (n, n); a_nnz (n,), a_cols (n, n): the
    count and columns of each row's non-zeros of A_k.
    cap : variance caps (n,).  x, p : state (n,) and covariance (n, n), updated.
    inp : float inputs, layout IN_*.  n_predict : periods to predict (0 = update only).
    n_rows : measurement rows filled by the caller; idx, zm, rv, grp : their state
    index, value, variance and sensor group (rows of one group contiguous); gyro
    rows are appended here.  gate_by_dof : (4,) thresholds.  grp_status (4,) out:
    0 absent, 1 accepted, 2 rejected; grp_nis (4,) out.  w : (5, n, n) and
    vec : (8, n) scratch.
    """
    for g in range(4):
        grp_status[g] = 0
        grp_nis[g] = math.nan
    for r in range(n_rows, grp.shape[0]):
        grp[r] = -1  # unused rows: the caller finds this period's rows by group alone
    v = vec[0]
    for i in range(4):
        v[i] = inp[i]
    for _ in range(n_predict):  # the held input, n_predict periods
        predict_input(inp, x, v)
        propagate(a, a_nnz, a_cols, b, q, cap, x, p, v, vec[1], w[0])
    code = health(x, p, w[1])
    if code != 0:
        return code
    if inp[IN_IMU] > 0.5 and inp[IN_HAVE_GYRO] > 0.5:
        n_rows = gyro_rows(inp, x, idx, zm, rv, grp, n_rows)
    if n_rows == 0:
        return 0
    innov = vec[2]
    gate(x, p, n_rows, idx, zm, rv, grp, gate_by_dof, grp_status, grp_nis, innov, w[2], vec[3])
    m = accepted_rows(n_rows, idx, rv, grp, grp_status, innov, vec[4], vec[5], vec[6])
    if m == 0:
        return 0
    if not update(x, p, m, vec[4], vec[5], vec[6], w, vec[3]):
        return 3
    return health(x, p, w[1])


@kernel("i8(f8[:, ::1], i8[::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[:, ::1], f8[::1], f8[::1], "
        "i8, i8, i8[::1], f8[::1], f8[::1], i8[::1], f8[::1], i8[::1], f8[::1], f8[:, :, ::1], f8[:, ::1], f8[::1], "
        "f8[::1], f8[::1])")
def step_kernel(a, a_nnz, a_cols, b, q, cap, x, p, du, inp, n_predict, n_rows, idx, zm, rv, grp, gate_by_dof,
                grp_status, grp_nis, w, vec, x_good, last_meas, out):
    """One step's compiled part: the input, :func:`period_kernel` and its bookkeeping.

    du : (4,) the step's input deviation; a non-finite one is replaced by zeros.
    x_good : (n,) set to x when the period is healthy.  last_meas : (n,) the
    measured values of the accepted position and attitude rows are stored in it.
    out : (24,) out, x[:12] then the diagonal of P[:12, :12].  The other
    arguments are :func:`period_kernel`'s.

    Returns ``code | rejected_du << 2 | present << 3``: the period's health code
    (0..3), whether du was replaced (0 or 1), and the bit mask of the gated
    sensor groups (bit g for group g) that had a sample this period.
    """
    d0, d1, d2, d3 = du[0], du[1], du[2], du[3]
    rejected_du = 0
    if math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2) and math.isfinite(d3):
        inp[0], inp[1], inp[2], inp[3] = d0, d1, d2, d3
    else:
        inp[0] = inp[1] = inp[2] = inp[3] = 0.0
        rejected_du = 1
    code = period_kernel(a, a_nnz, a_cols, b, q, cap, x, p, inp, n_predict, n_rows, idx, zm, rv, grp,
                         gate_by_dof, grp_status, grp_nis, w, vec)
    present = 0
    for g in range(4):
        if grp_status[g] != 0:
            present |= 1 << g
    for r in range(grp.shape[0]):
        g = grp[r]
        if 0 <= g < 3 and grp_status[g] == 1:  # GNSS, barometer, attitude rows (not the gyro's)
            last_meas[idx[r]] = zm[r]
    if code == 0:
        for i in range(x.shape[0]):
            x_good[i] = x[i]
    fill_output(x, p, out)
    return code | rejected_du << 2 | present << 3


@kernel("void(f8[::1], f8[:, ::1], f8[::1])")
def fill_output(x, p, out):
    """out[:12] = x[:12], out[12:24] = the diagonal of P[:12, :12]."""
    for i in range(12):
        out[i] = x[i]
        out[12 + i] = p[i, i]
