"""Compiled rotor plant (``plant.kind = "rotors"``): the same equations as :mod:`flatform.plant`.

Selected once per team by the engine (a team whose runs all have the ideal plant never calls
this; the ideal kernel's physics is unchanged). One agent at a time, the 16 states (the 12
of eq. 3 and 4 rotor speeds) integrated with RK4, the rotor speed command held over the
control period (zero-order hold, as the input of the ideal plant), the wind too.

Parameter row ``PL[i]`` (``NPL`` entries, built by :func:`plant_rows`):
``PL_M, PL_IXX.. PL_IZZ, PL_G`` the plant's true rigid body; ``PL_MIX`` the nominal mixer
inverse (16, row major); ``PL_KETA`` (4) per-rotor thrust coefficients; ``PL_KM`` (4) the
signed per-rotor yaw coefficients dir_i k_m,i; ``PL_POS`` (12) rotor positions (rotor-major);
``PL_WMIN``, ``PL_WMAX`` rotor speed limits; ``PL_TAU`` motor time constant; ``PL_KD`` (3)
rotor drag [k_d, k_d, k_z]; ``PL_CD`` (3) parasitic drag.
"""

from __future__ import annotations

import math
from typing import Sequence

import numba as nb
import numpy as np

from ._layout import NUMBA_OPTS

__all__ = ["NPL", "plant_rows", "plant_arrays", "wind_chunk", "rotor_command", "rk4_plant", "plant_rhs_py", "rk4_plant_py"]

PL_M, PL_IXX, PL_IYY, PL_IZZ, PL_G = 0, 1, 2, 3, 4
PL_MIX = 5
PL_KETA = 21
PL_KM = 25
PL_POS = 29
PL_WMIN, PL_WMAX, PL_TAU = 41, 42, 43
PL_KD = 44
PL_CD = 47
NPL = 50


def plant_rows(plants: Sequence) -> np.ndarray:
    """The kernel's parameter rows of a team's rotor plants.

    Parameters
    ----------
    plants : sequence of RotorPlant
        One per agent (:class:`flatform.plant.RotorPlant`).

    Returns
    -------
    ndarray, shape (n, NPL)
        The rows (layout in the module docstring).
    """
    PL = np.zeros((len(plants), NPL))
    for i, p in enumerate(plants):
        PL[i, PL_M] = p.body.mass
        PL[i, PL_IXX : PL_IZZ + 1] = p.body.inertia
        PL[i, PL_G] = p.body.gravity
        PL[i, PL_MIX : PL_MIX + 16] = np.asarray(p.mixer_inverse).reshape(16)
        PL[i, PL_KETA : PL_KETA + 4] = p.k_eta
        PL[i, PL_KM : PL_KM + 4] = np.asarray(p.rotor_dir) * np.asarray(p.k_m)
        PL[i, PL_POS : PL_POS + 12] = np.asarray(p.rotor_pos).reshape(12)
        PL[i, PL_WMIN], PL[i, PL_WMAX], PL[i, PL_TAU] = p.speed_min, p.speed_max, p.tau_m
        PL[i, PL_KD : PL_KD + 3] = p.rotor_drag
        PL[i, PL_CD : PL_CD + 3] = p.parasitic_drag
    return PL


@nb.njit(inline="always", **NUMBA_OPTS)
def rotor_command(u, pl, wc):
    """The mixer (flatform.plant.rotor_speed_command): wc = sqrt(clip(A_nom^-1 u)); returns True if clipped."""
    lo = pl[PL_WMIN] * pl[PL_WMIN]
    hi = pl[PL_WMAX] * pl[PL_WMAX]
    sat = False
    for r in range(4):
        w2 = 0.0
        for c in range(4):
            w2 += pl[PL_MIX + 4 * r + c] * u[c]
        if w2 < lo:
            w2 = lo
            sat = True
        elif w2 > hi:
            w2 = hi
            sat = True
        wc[r] = math.sqrt(w2)
    return sat


@nb.njit(inline="always", **NUMBA_OPTS)
def _plant_rhs(s, wc, pl, wx, wy, wz, out):
    """ds/dt of the rotor plant (flatform.plant.plant_dynamics), s and out (16,)."""
    fi, th, ps = s[6], s[7], s[8]
    fd, td, pd = s[9], s[10], s[11]
    sf, cf = math.sin(fi), math.cos(fi)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    R00 = cp * ct
    R01 = cp * st * sf - cf * sp
    R02 = sp * sf + cp * cf * st
    R10 = ct * sp
    R11 = cp * cf + sp * st * sf
    R12 = cf * sp * st - cp * sf
    R20 = -st
    R21 = ct * sf
    R22 = ct * cf
    p = fd - st * pd  # eq. (6)
    q = cf * td + ct * sf * pd
    r = -sf * td + ct * cf * pd
    ax, ay, az = s[3] - wx, s[4] - wy, s[5] - wz  # airspeed, world (multirotor.py l. 290)
    vbx = R00 * ax + R10 * ay + R20 * az  # R^T (v - w)
    vby = R01 * ax + R11 * ay + R21 * az
    vbz = R02 * ax + R12 * ay + R22 * az
    lag = pl[PL_TAU] > 0.0
    kdx, kdy, kdz = pl[PL_KD], pl[PL_KD + 1], pl[PL_KD + 2]
    Fx = Fy = Fz = 0.0
    Mx = My = Mz = 0.0
    for i in range(4):
        w = s[12 + i] if lag else wc[i]
        rx, ry, rz = pl[PL_POS + 3 * i], pl[PL_POS + 3 * i + 1], pl[PL_POS + 3 * i + 2]
        lx = vbx + (q * rz - r * ry)  # local airspeed at the hub (l. 338)
        ly = vby + (r * rx - p * rz)
        lz = vbz + (p * ry - q * rx)
        w2 = w * w
        fx = -w * kdx * lx  # rotor drag H (l. 348)
        fy = -w * kdy * ly
        fz = pl[PL_KETA + i] * w2 - w * kdz * lz  # thrust (l. 341)
        Fx += fx
        Fy += fy
        Fz += fz
        Mx += ry * fz - rz * fy  # r x (T + H) (l. 361)
        My += rz * fx - rx * fz
        Mz += rx * fy - ry * fx + pl[PL_KM + i] * w2  # yaw torque (l. 362)
    vn = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)  # parasitic drag (l. 346)
    Fx -= vn * pl[PL_CD] * vbx
    Fy -= vn * pl[PL_CD + 1] * vby
    Fz -= vn * pl[PL_CD + 2] * vbz
    m, g = pl[PL_M], pl[PL_G]
    ixx, iyy, izz = pl[PL_IXX], pl[PL_IYY], pl[PL_IZZ]
    out[0] = s[3]
    out[1] = s[4]
    out[2] = s[5]
    out[3] = (R00 * Fx + R01 * Fy + R02 * Fz) / m  # eq. (3): m v_dot = -m g e3 + R F_b
    out[4] = (R10 * Fx + R11 * Fy + R12 * Fz) / m
    out[5] = (R20 * Fx + R21 * Fy + R22 * Fz - m * g) / m
    out[6] = fd
    out[7] = td
    out[8] = pd
    pdot = (Mx - (izz - iyy) * q * r) / ixx  # eq. (3): J Omega_dot = M - Omega x J Omega
    qdot = (My - (ixx - izz) * r * p) / iyy
    rdot = (Mz - (iyy - ixx) * p * q) / izz
    b0 = pdot + ct * td * pd  # Theta_dd = T^-1 (Omega_dot - T_dot Theta_dot), as sim/_physics.py
    b1 = qdot - (-sf * fd * td + (-st * td * sf + ct * cf * fd) * pd)
    b2 = rdot - (-cf * fd * td + (-st * td * cf - ct * sf * fd) * pd)
    y2 = (sf * b1 + cf * b2) / ct
    out[9] = b0 + st * y2
    out[10] = cf * b1 - sf * b2
    out[11] = y2
    for i in range(4):
        out[12 + i] = (wc[i] - s[12 + i]) / pl[PL_TAU] if lag else 0.0  # motors (l. 281)


@nb.njit(**NUMBA_OPTS)
def rk4_plant(X, XR, U, PL, WIND, step, i, dt, nsub, SAT):
    """``nsub`` RK4 steps of agent i's rotor plant; X (n, 12) and XR (n, 4) rotor speeds in place.

    The rotor command comes from U[i] through the mixer (clipped: SAT[i] += 1 for this
    control period), the wind from WIND[step, i] (no wind when WIND has no rows)."""
    pl = PL[i]
    wc = np.empty(4)
    if rotor_command(U[i], pl, wc):
        SAT[i] += 1
    wx = wy = wz = 0.0
    if WIND.shape[0] > 0:
        wx, wy, wz = WIND[step, i, 0], WIND[step, i, 1], WIND[step, i, 2]
    s = np.empty(16)
    for j in range(12):
        s[j] = X[i, j]
    for j in range(4):
        s[12 + j] = XR[i, j]
    st = np.empty(16)
    k = np.empty(16)
    ks = np.empty(16)
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for _ in range(nsub):
        _plant_rhs(s, wc, pl, wx, wy, wz, k)
        for j in range(16):
            ks[j] = k[j]
            st[j] = s[j] + h2 * k[j]
        _plant_rhs(st, wc, pl, wx, wy, wz, k)
        for j in range(16):
            ks[j] = ks[j] + 2.0 * k[j]
            st[j] = s[j] + h2 * k[j]
        _plant_rhs(st, wc, pl, wx, wy, wz, k)
        for j in range(16):
            ks[j] = ks[j] + 2.0 * k[j]
            st[j] = s[j] + dt * k[j]
        _plant_rhs(st, wc, pl, wx, wy, wz, k)
        for j in range(16):
            s[j] = s[j] + h6 * (ks[j] + k[j])
    for j in range(12):
        X[i, j] = s[j]
    for j in range(4):
        XR[i, j] = s[12 + j] if pl[PL_TAU] > 0.0 else wc[j]


@nb.njit(**NUMBA_OPTS)
def plant_rhs_py(s, wc, pl, wind):
    """Test hook: ds/dt (16,) of one agent's compiled rotor plant."""
    out = np.empty(16)
    _plant_rhs(s, wc, pl, wind[0], wind[1], wind[2], out)
    return out


@nb.njit(**NUMBA_OPTS)
def rk4_plant_py(s, u, pl, wind, dt, nsub):
    """Test hook: the compiled integrator on one agent, returns (new state (16,), saturated count)."""
    X = s[:12].copy().reshape(1, 12)
    XR = s[12:].copy().reshape(1, 4)
    W = wind.copy().reshape(1, 1, 3)
    SAT = np.zeros(1, dtype=np.int64)
    rk4_plant(X, XR, u.reshape(1, 4), pl.reshape(1, pl.shape[0]), W, 0, 0, dt, nsub, SAT)
    out = np.empty(16)
    out[:12] = X[0]
    out[12:] = XR[0]
    return out, SAT[0]


def plant_arrays(built: Sequence, U0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rotor plant's kernel arrays of a team (a batch: its runs concatenated).

    Parameters
    ----------
    built : sequence of BuiltScenario
        The runs; all with ``plants`` (rotor plant) or all without (ideal plant).
    U0 : ndarray, shape (N, 4)
        The initial held inputs (the rotors start at the speeds the mixer commands for them).

    Returns
    -------
    XR : ndarray, shape (N, 4)
        Initial rotor speeds, rad/s (zeros for the ideal plant).
    PL : ndarray, shape (N, NPL) or (0, NPL)
        Parameter rows; no rows for the ideal plant.
    SAT : ndarray of int64, shape (N,)
        Saturation counters (zeros).

    Raises
    ------
    ParameterError
        If some runs have the rotor plant and others the ideal one.
    """
    from ..errors import ParameterError

    N = U0.shape[0]
    kinds = {b.plants is None for b in built}
    if len(kinds) > 1:
        raise ParameterError("a batch shares plant.kind: run the ideal-plant and the rotor-plant scenarios as separate batches")
    SAT = np.zeros(N, dtype=np.int64)
    if built[0].plants is None:
        return np.zeros((N, 4)), np.zeros((0, NPL)), SAT
    PL = plant_rows([p for b in built for p in b.plants])
    XR = np.empty((N, 4))
    for i in range(N):
        rotor_command(U0[i], PL[i], XR[i])
    return XR, PL, SAT


def wind_chunk(sources, k0: int, m: int, n: int) -> np.ndarray:
    """The wind of control steps k0 .. k0 + m - 1 of every run, as the kernel reads it.

    Parameters
    ----------
    sources : sequence of objects with ``samples(k0, n_steps)``, or None
        One per run (``flatform.wind.WindField``: world-frame wind, m/s, shape
        (n_steps, n_agents, 3), at the start of each control period); None: no wind.
    k0, m : int
        First control step and number of steps.
    n : int
        Agents per run.

    Returns
    -------
    ndarray, shape (m, R n, 3), or (0, R n, 3) without wind
        m/s.
    """
    if sources is None:
        return np.zeros((0, 0, 3))
    return np.ascontiguousarray(np.concatenate([np.asarray(s.samples(k0, m), dtype=float).reshape(m, n, 3) for s in sources], axis=1))
