"""Compiled hot loop: physics (RK4), sensing, guidance, observer, control, for all agents.

The same equations as the numpy modules (:mod:`flatform.vehicle`, :mod:`flatform.formation`,
:mod:`flatform.observer`, :mod:`flatform.control`), written scalar by scalar so numba can
compile them (``cache=True``). Tests run both paths on the same scenarios and compare.

Layout: one row per agent. A batch of independent runs is one big team whose graph is the
disjoint union of the runs' graphs (agents never see another run), so batching over runs
and over agents is the same loop.

Everything agent i's controller reads is gathered in :func:`_control_agent` from: its own
measured state, its neighbours' measured positions (and velocities when ``P_MEASVEL``), and
the reference samples if it is a leader. The one exception is the ``ideal`` feedforward
mode, an oracle that reads the neighbours' true derivatives (an upper bound, documented).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..flatness import flat_terms_jit

# ---- per-agent parameter columns (P[i, col]) ------------------------------------------
P_M, P_IXX, P_IYY, P_IZZ, P_G, P_FMAX, P_FMIN, P_TQX, P_TQY, P_TQZ = range(10)
P_LAW = 10  # 0 exact (14-15), 1 small-angle (16-18), 2 cascaded baseline
P_KX = 11  # 11..14: k1..k4 on X
P_KY = 15  # 15..18
P_KZ1, P_KZ2, P_KPSI1, P_KPSI2 = 19, 20, 21, 22
P_KP, P_KD = 23, 24  # cascaded outer loop
P_KPATT = 25  # 25..27
P_KDATT = 28  # 28..30
P_MAXTILT = 31  # rad
P_CASCFF = 32  # cascaded baseline uses the feedforward (1) or not (0)
P_FF = 33  # 0 none, 1 observer, 2 observer-saturated (33-34), 3 ideal
P_B = 34  # 34..37: b1..b4 of (33)
P_TCONV = 38
P_LEADER = 39
P_OFF = 40  # 40..42 offsets d_i0
P_YAWSP = 43  # desired yaw of a follower
P_MEASVEL = 44  # neighbours' velocities are measured (1) or not (0)
P_REF = 45  # index of the reference this agent's run uses
P_OBSINIT = 46  # 1: observer starts from the first measurement, 0: from zero
NP = 47

LAW_EXACT, LAW_SMALL, LAW_CASCADED = 0, 1, 2
FF_NONE, FF_OBSERVER, FF_SATURATED, FF_IDEAL = 0, 1, 2, 3

STATUS_RUNNING, STATUS_DIVERGED_NONFINITE, STATUS_DIVERGED_TILT = 0, 1, 2

_CACHE = True


@nb.njit(cache=_CACHE, inline="always")
def _rhs(x, u, m, ixx, iyy, izz, g, out):
    """Eq. (3): x_dot for one agent. x (12,), u (4,), out (12,)."""
    sf, cf = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    sp, cp = math.sin(x[8]), math.cos(x[8])
    fd, td, pd = x[9], x[10], x[11]
    f = u[0] / m
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (sp * sf + cp * cf * st) * f  # R e3 F / m  (eq. 5)
    out[4] = (cf * sp * st - cp * sf) * f
    out[5] = (ct * cf * u[0] - m * g) / m  # exact zero at hover
    out[6] = fd
    out[7] = td
    out[8] = pd
    # eq. (6): Omega = T Theta_dot
    p = fd - st * pd
    q = cf * td + ct * sf * pd
    r = -sf * td + ct * cf * pd
    # eq. (3): J Omega_dot = tau - Omega x J Omega
    pdot = (u[1] - (izz - iyy) * q * r) / ixx
    qdot = (u[2] - (ixx - izz) * r * p) / iyy
    rdot = (u[3] - (iyy - ixx) * p * q) / izz
    # Theta_dd = T^-1 (Omega_dot - T_dot Theta_dot)
    b0 = pdot + ct * td * pd
    b1 = qdot - (-sf * fd * td + (-st * td * sf + ct * cf * fd) * pd)
    b2 = rdot - (-cf * fd * td + (-st * td * cf - ct * sf * fd) * pd)
    y2 = (sf * b1 + cf * b2) / ct
    out[9] = b0 + st * y2
    out[10] = cf * b1 - sf * b2
    out[11] = y2


@nb.njit(cache=_CACHE)
def _rk4_hold(x, u, m, ixx, iyy, izz, g, dt, nsub, k1, k2, k3, k4, xt):
    """``nsub`` classic RK4 steps of size dt with the input held (zero-order hold)."""
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for _ in range(nsub):
        _rhs(x, u, m, ixx, iyy, izz, g, k1)
        for j in range(12):
            xt[j] = x[j] + h2 * k1[j]
        _rhs(xt, u, m, ixx, iyy, izz, g, k2)
        for j in range(12):
            xt[j] = x[j] + h2 * k2[j]
        _rhs(xt, u, m, ixx, iyy, izz, g, k3)
        for j in range(12):
            xt[j] = x[j] + dt * k3[j]
        _rhs(xt, u, m, ixx, iyy, izz, g, k4)
        for j in range(12):
            x[j] = x[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@nb.njit(cache=_CACHE)
def rk4_hold_py(x, u, m, ixx, iyy, izz, g, dt, nsub):
    """Test hook: integrate one agent, returns the new state."""
    xx = x.copy()
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xt = np.empty(12)
    _rk4_hold(xx, u, m, ixx, iyy, izz, g, dt, nsub, k1, k2, k3, k4, xt)
    return xx


@nb.njit(cache=_CACHE)
def rhs_py(x, u, m, ixx, iyy, izz, g):
    """Test hook: x_dot of one agent."""
    out = np.empty(12)
    _rhs(x, u, m, ixx, iyy, izz, g, out)
    return out


@nb.njit(cache=_CACHE, inline="always")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=_CACHE, inline="always")
def _sat(a, b):
    """sigma_b(a) = sign(a) min(|a|, b) (Notations)."""
    if a > b:
        return b
    if a < -b:
        return -b
    return a


@nb.njit(cache=_CACHE)
def _true_derivs(x, u, m, ixx, iyy, izz, g, out):
    """Derivatives 0..4 of the position under the held input (the ``ideal`` oracle).

    acc = F/m R e3 - g e3; jerk = F/m R (Omega x e3); snap = F/m R (Omega x (Omega x e3)
    + Omega_dot x e3), exact while the input is held. out (5, 3).
    """
    sf, cf = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    sp, cp = math.sin(x[8]), math.cos(x[8])
    fd, td, pd = x[9], x[10], x[11]
    f = u[0] / m
    p = fd - st * pd
    q = cf * td + ct * sf * pd
    r = -sf * td + ct * cf * pd
    pdot = (u[1] - (izz - iyy) * q * r) / ixx
    qdot = (u[2] - (ixx - izz) * r * p) / iyy
    # body vectors: w1 = Omega x e3 = (q, -p, 0); w2 = Omega x w1 + Omega_dot x e3
    w1x, w1y, w1z = q, -p, 0.0
    w2x = q * w1z - r * w1y + qdot
    w2y = r * w1x - p * w1z - pdot
    w2z = p * w1y - q * w1x
    R00 = cp * ct
    R01 = cp * st * sf - cf * sp
    R02 = sp * sf + cp * cf * st
    R10 = ct * sp
    R11 = cp * cf + sp * st * sf
    R12 = cf * sp * st - cp * sf
    R20 = -st
    R21 = ct * sf
    R22 = ct * cf
    for j in range(3):
        out[0, j] = x[j]
        out[1, j] = x[3 + j]
    out[2, 0] = f * R02
    out[2, 1] = f * R12
    out[2, 2] = f * R22 - g
    out[3, 0] = f * (R00 * w1x + R01 * w1y + R02 * w1z)
    out[3, 1] = f * (R10 * w1x + R11 * w1y + R12 * w1z)
    out[3, 2] = f * (R20 * w1x + R21 * w1y + R22 * w1z)
    out[4, 0] = f * (R00 * w2x + R01 * w2y + R02 * w2z)
    out[4, 1] = f * (R10 * w2x + R11 * w2y + R12 * w2z)
    out[4, 2] = f * (R20 * w2x + R21 * w2y + R22 * w2z)


@nb.njit(cache=_CACHE)
def true_derivs_py(x, u, m, ixx, iyy, izz, g):
    out = np.empty((5, 3))
    _true_derivs(x, u, m, ixx, iyy, izz, g, out)
    return out


@nb.njit(cache=_CACHE)
def _torque_map(x, t0, t1, t2, ixx, iyy, izz, out_u):
    """Corrected eq. (12): tau = J (T tau_bar + T_dot Theta_dot) + Omega x J Omega."""
    sf, cf = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    fd, td, pd = x[9], x[10], x[11]
    p = fd - st * pd
    q = cf * td + ct * sf * pd
    r = -sf * td + ct * cf * pd
    od0 = t0 - st * t2 + (-ct * td * pd)
    od1 = cf * t1 + ct * sf * t2 + (-sf * fd * td + (-st * td * sf + ct * cf * fd) * pd)
    od2 = -sf * t1 + ct * cf * t2 + (-cf * fd * td + (-st * td * cf - ct * sf * fd) * pd)
    out_u[1] = ixx * od0 + (izz - iyy) * q * r
    out_u[2] = iyy * od1 + (ixx - izz) * r * p
    out_u[3] = izz * od2 + (iyy - ixx) * p * q


@nb.njit(cache=_CACHE)
def _control_agent(i, t, k, MEAS, P, indptr, indices, REF, Z, AD, BD, DER, U, GP, FF, ZREC):
    """One control update of agent i (guidance (30), observer (20), feedforward (33-34), law).

    Writes U[i] (inputs, after actuator limits), GP[i] (guidance position), FF[i] (4, 3)
    feedforward used and ZREC[i] (3, 5) the observer estimate used (before its update).
    """
    x = MEAS[i]
    lead = P[i, P_LEADER]
    ridx = int(P[i, P_REF])
    s = indptr[i]
    e = indptr[i + 1]
    denom = (e - s) + lead
    # ---- eq. (30): guidance from neighbours' measured positions ----
    gp = np.zeros(3)
    gv = np.zeros(3)
    measvel = P[i, P_MEASVEL] > 0.5
    for a in range(3):
        acc_p = 0.0
        acc_v = 0.0
        for jj in range(s, e):
            j = indices[jj]
            acc_p += MEAS[j, a] + P[i, P_OFF + a] - P[j, P_OFF + a]  # X_j + d_ij
            if measvel:
                acc_v += MEAS[j, 3 + a]
        if lead > 0.5:
            acc_p += REF[ridx, k, 0, a] + P[i, P_OFF + a]
            acc_v += REF[ridx, k, 1, a]
        gp[a] = acc_p / denom
        gv[a] = acc_v / denom if measvel else 0.0
        GP[i, a] = gp[a]
    if lead > 0.5:
        yd0 = REF[ridx, k, 0, 3]
        yd1 = REF[ridx, k, 1, 3]
        yd2 = REF[ridx, k, 2, 3]
    else:
        yd0 = P[i, P_YAWSP]
        yd1 = 0.0
        yd2 = 0.0
    # ---- feedforward of the derivatives of the guidance vector ----
    ff = np.zeros((4, 3))
    mode = int(P[i, P_FF])
    if mode == FF_OBSERVER or mode == FF_SATURATED:
        saturate = mode == FF_SATURATED and t <= P[i, P_TCONV]
        if k == 0 and P[i, P_OBSINIT] > 0.5:
            for a in range(3):
                Z[i, a, 0] = gp[a]
                Z[i, a, 1] = gv[a] if measvel else 0.0
        for a in range(3):
            for o in range(5):
                ZREC[i, a, o] = Z[i, a, o]
            for o in range(4):
                val = Z[i, a, o + 1]
                if saturate:
                    val = _sat(val, P[i, P_B + o])  # eq. (33) with bounds (34)
                ff[o, a] = val
            # eq. (20), discretized: z(k+1) = Ad z(k) + Bd y(k)
            znew = np.empty(5)
            for r in range(5):
                acc = BD[i, r, 0] * gp[a] + BD[i, r, 1] * gv[a]
                for c in range(5):
                    acc += AD[i, r, c] * Z[i, a, c]
                znew[r] = acc
            for r in range(5):
                Z[i, a, r] = znew[r]
    elif mode == FF_IDEAL:
        for a in range(3):
            for o in range(4):
                acc = 0.0
                for jj in range(s, e):
                    acc += DER[indices[jj], o + 1, a]
                if lead > 0.5:
                    acc += REF[ridx, k, o + 1, a]
                ff[o, a] = acc / denom
    for o in range(4):
        for a in range(3):
            FF[i, o, a] = ff[o, a]
    # ---- control law ----
    m = P[i, P_M]
    g = P[i, P_G]
    ixx, iyy, izz = P[i, P_IXX], P[i, P_IYY], P[i, P_IZZ]
    law = int(P[i, P_LAW])
    u = np.empty(4)
    k1z, k2z = P[i, P_KZ1], P[i, P_KZ2]
    if law == LAW_CASCADED and P[i, P_CASCFF] < 0.5:
        for o in range(4):
            for a in range(3):
                ff[o, a] = 0.0
    # eq. (10): altitude
    ez = x[2] - gp[2]
    ezd = x[5] - ff[0, 2]
    vz = ff[1, 2] - k2z * ezd - k1z * ez
    z3 = ff[2, 2] - k2z * (vz - ff[1, 2]) - k1z * ezd
    z4 = ff[3, 2] - k2z * (z3 - ff[2, 2]) - k1z * (vz - ff[1, 2])
    u[0] = m * (vz + g) / (math.cos(x[7]) * math.cos(x[6]))
    if law == LAW_CASCADED:
        kp, kd = P[i, P_KP], P[i, P_KD]
        axd = ff[1, 0] + kp * (gp[0] - x[0]) + kd * (ff[0, 0] - x[3])
        ayd = ff[1, 1] + kp * (gp[1] - x[1]) + kd * (ff[0, 1] - x[4])
        W = vz + g
        c, sn = math.cos(x[8]), math.sin(x[8])
        num_t = axd * c + ayd * sn
        th_d = math.atan2(num_t, W)  # (A3)
        ph_d = math.atan2(axd * sn - ayd * c, math.hypot(num_t, W))
        mt = P[i, P_MAXTILT]
        th_d = min(max(th_d, -mt), mt)
        ph_d = min(max(ph_d, -mt), mt)
        t0 = P[i, P_KPATT] * (ph_d - x[6]) - P[i, P_KDATT] * x[9]
        t1 = P[i, P_KPATT + 1] * (th_d - x[7]) - P[i, P_KDATT + 1] * x[10]
        t2 = P[i, P_KPATT + 2] * _wrap(yd0 - x[8]) + P[i, P_KDATT + 2] * (yd1 - x[11]) + yd2
    else:
        # yaw row of (15)/(18)
        t2 = yd2 - P[i, P_KPSI2] * (x[11] - yd1) - P[i, P_KPSI1] * _wrap(x[8] - yd0)
        if law == LAW_EXACT:
            ax, ay, jx, jy, A11, A12, A21, A22, zx, zy = flat_terms_jit(
                x[6], x[7], x[8], x[9], x[10], x[11], t2, vz + g, z3, z4
            )
        else:
            # eq. (16): Xdd = g theta, Ydd = -g phi
            ax = g * x[7]
            ay = -g * x[6]
            jx = g * x[10]
            jy = -g * x[9]
            A11 = A12 = A21 = A22 = zx = zy = 0.0
        kx = P[i, P_KX:P_KX + 4]
        ky = P[i, P_KY:P_KY + 4]
        # eqs. (14)/(17)/(33)
        v1 = ff[3, 0] - kx[3] * (jx - ff[2, 0]) - kx[2] * (ax - ff[1, 0]) - kx[1] * (x[3] - ff[0, 0]) - kx[0] * (x[0] - gp[0])
        v2 = ff[3, 1] - ky[3] * (jy - ff[2, 1]) - ky[2] * (ay - ff[1, 1]) - ky[1] * (x[4] - ff[0, 1]) - ky[0] * (x[1] - gp[1])
        if law == LAW_EXACT:
            # eq. (15): [phi_dd, theta_dd] = A^-1 (v - zeta)
            r1 = v1 - zx
            r2 = v2 - zy
            det = A11 * A22 - A12 * A21
            t0 = (A22 * r1 - A12 * r2) / det
            t1 = (-A21 * r1 + A11 * r2) / det
        else:
            t0 = -v2 / g  # eq. (18)
            t1 = v1 / g
    _torque_map(x, t0, t1, t2, ixx, iyy, izz, u)
    # actuator limits
    u[0] = min(max(u[0], P[i, P_FMIN]), P[i, P_FMAX])
    for a in range(3):
        lim = P[i, P_TQX + a]
        u[1 + a] = min(max(u[1 + a], -lim), lim)
    for a in range(4):
        U[i, a] = u[a]


def _advance_impl(k0, n_steps, nsub, dt, dt_ctrl, X, U, Z, DER, P, indptr, indices, AD, BD, REF,
                  NOISE, rec_every, rec_start, REC_X, REC_U, REC_GP, REC_FF, REC_Z, rec_est, tilt_cos_min, FAIL):
    """Advance the team by ``n_steps`` control periods starting at global control step k0.

    Returns (status, steps_done, n_records_written). ``FAIL`` (n,) gets per-agent codes.
    """
    n = X.shape[0]
    MEAS = np.empty_like(X)
    GP = np.empty((n, 3))
    FF = np.empty((n, 4, 3))
    ZREC = np.zeros((n, 3, 5))
    use_noise = NOISE.shape[0] > 0
    n_rec = 0
    status = STATUS_RUNNING
    for step in range(n_steps):
        k = k0 + step
        t = k * dt_ctrl
        # sensors
        for i in nb.prange(n):
            for j in range(12):
                MEAS[i, j] = X[i, j] + (NOISE[step, i, j] if use_noise else 0.0)
        # the ideal oracle: true derivatives of every agent under its held input
        if DER.shape[0] > 0:
            for i in nb.prange(n):
                _true_derivs(X[i], U[i], P[i, P_M], P[i, P_IXX], P[i, P_IYY], P[i, P_IZZ], P[i, P_G], DER[i])
        for i in nb.prange(n):
            _control_agent(i, t, k, MEAS, P, indptr, indices, REF, Z, AD, BD, DER, U, GP, FF, ZREC)
        if (k - rec_start) % rec_every == 0 and k >= rec_start:
            r = n_rec
            for i in nb.prange(n):
                for j in range(12):
                    REC_X[r, i, j] = X[i, j]
                for j in range(4):
                    REC_U[r, i, j] = U[i, j]
                for j in range(3):
                    REC_GP[r, i, j] = GP[i, j]
                if rec_est:
                    for o in range(4):
                        for a in range(3):
                            REC_FF[r, i, o, a] = FF[i, o, a]
                    for a in range(3):
                        for o in range(5):
                            REC_Z[r, i, a, o] = ZREC[i, a, o]
            n_rec += 1
        # physics, zero-order hold
        for i in nb.prange(n):
            k1 = np.empty(12)
            k2 = np.empty(12)
            k3 = np.empty(12)
            k4 = np.empty(12)
            xt = np.empty(12)
            xi = X[i]
            _rk4_hold(xi, U[i], P[i, P_M], P[i, P_IXX], P[i, P_IYY], P[i, P_IZZ], P[i, P_G], dt, nsub, k1, k2, k3, k4, xt)
            ok = True
            for j in range(12):
                if not math.isfinite(xi[j]):
                    ok = False
            if not ok:
                FAIL[i] = STATUS_DIVERGED_NONFINITE
            elif math.cos(xi[6]) * math.cos(xi[7]) < tilt_cos_min:
                FAIL[i] = STATUS_DIVERGED_TILT
        for i in range(n):
            if FAIL[i] != 0:
                status = FAIL[i]
        if status != STATUS_RUNNING:
            return status, step + 1, n_rec
    return status, n_steps, n_rec


advance_serial = nb.njit(cache=_CACHE)(_advance_impl)
advance_parallel = nb.njit(cache=_CACHE, parallel=True)(_advance_impl)
