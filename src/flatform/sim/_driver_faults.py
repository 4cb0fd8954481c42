"""The compiled driver with sensing and communication faults (:mod:`flatform.faults`, issue 14).

A separate kernel, selected once per team when a run has a ``faults`` section, so that the
fault-free kernel of :mod:`flatform.sim._driver` stays as it was (bit for bit, and as fast).
The loop is that kernel's (see its docstring) with these differences: the measurement is
y = Q(x + noise + sensor faults) at the measurement steps and held between; every agent's
message of period k goes into a ring ``MRING`` of the last max_age + 1 periods, and agent i's
neighbour row of CSR entry jj is the message of step ``k - AGE[step, jj]`` with its age in
``NB_AGE`` (negative: none); the step is :func:`flatform.agent.agent_step_faults_inline` on
a working parameter row per agent (``PW``: the leader flag is off and the altitude guidance
is the landing profile in the hold / land modes); a fallen agent gets zero input and is out
of the divergence checks. The estimate messages of the distributed reference mode ride the
same links: their age is ``P_EDELAY`` + the link's age.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..agent import (
    FF_DISTRIBUTED,
    FF_IDEAL,
    MSG_LEN,
    NB_AGE,
    NB_LEN,
    NB_OFF,
    P_EDELAY,
    P_FF,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_LEADER,
    P_M,
    P_OFF,
    P_REF,
    P_STALE,
    P_ZCONST,
    P_ZD,
    STALE_DROP,
    agent_message,
    agent_step_faults_inline,
)
from ..faults.timeline import MODE_FALL, MODE_LAND, MODE_NORMAL
from ._cache import named_copy
from ._layout import CTRL_CHUNK, NROW, NUMBA_OPTS, R_X, STATUS_RUNNING, W
from ._physics import check_agent, gather_block, lanes, rk4_block, rk4_scalar, true_derivs
from ._plant import rk4_plant

__all__ = ["advance_faults_serial", "advance_faults_parallel"]


def _advance_faults_impl(
    k0,
    n_steps,
    nsub,
    dt,
    dt_ctrl,
    X,
    U,
    Z,
    DER,
    P,
    indptr,
    indices,
    AD,
    BD,
    REF,
    XI,
    RING,
    SRC,
    PHI,
    NOISE,
    rec_every,
    rec_start,
    REC_X,
    REC_U,
    REC_GP,
    REC_FF,
    REC_Z,
    rec_est,
    tilt_cos_min,
    FAIL,
    scalar_physics,
    FROZEN,
    XR,
    PL,
    WIND,
    SAT,
    AGE,
    MODE,
    SADD,
    MRING,
    MEAS,
    QSTEP,
    MEVERY,
    PW,
    GPM,
    LAND,
):
    """:func:`flatform.sim._driver._advance_impl` with the faults of :mod:`flatform.faults`.

    The same loop (arguments, records, divergence, frozen runs) plus, per control step
    ``step`` of the call: ``AGE[step, jj]`` the age of the message CSR entry jj delivers
    (-1: none), ``MODE[step, i]`` agent i's mode (``flatform.faults.MODE_*``), ``SADD[step]``
    the additive sensor faults ((0, n, 12): none). Persistent across calls: ``MRING``
    (n_mring, n, MSG_LEN) the measurement messages of the last periods, ``MEAS`` (n, 12) the
    held measurement, ``PW`` (n, NP) the working parameter rows (leader flag and altitude
    guidance per mode), ``GPM`` (n, 3) the last guidance. Per agent: ``QSTEP`` (n, 12)
    quantization steps, ``MEVERY`` (n,) measurement period in control periods, ``LAND``
    (n, 2) landing speed (m/s) and altitude (m).
    """
    n = X.shape[0]
    use_noise = NOISE.shape[0] > 0
    use_sadd = SADD.shape[0] > 0
    n_mring = MRING.shape[0]
    GP = GPM
    FF = np.empty((n, 4, 3))
    ZREC = np.zeros((n, 3, 5))
    # messages: every agent's of this period (MSG), and what each step writes (MSGOUT)
    MSGOUT = np.empty((n, MSG_LEN))
    # per chunk of CTRL_CHUNK agents, a scratch inbox: agent i's neighbour rows (and their
    # true derivatives for the ideal oracle), gathered before its step
    maxdeg = 1
    for i in range(n):
        maxdeg = max(maxdeg, indptr[i + 1] - indptr[i])
    nchunks = (n + CTRL_CHUNK - 1) // CTRL_CHUNK
    INBOX = np.empty((nchunks, maxdeg, NB_LEN))
    need_der = DER.shape[0] > 0
    INDER = np.empty((nchunks, maxdeg if need_der else 0, 5, 3))
    # the estimate parts of the neighbours' messages and their ages, per chunk
    n_ring = RING.shape[0]
    ESTBOX = np.zeros((nchunks, maxdeg, XI.shape[1], XI.shape[2]))
    AGEBOX = np.full((nchunks, maxdeg), -1, dtype=np.int64)
    nblocks = (n + W - 1) // W
    # zeros, not empty: the stage updates sweep all W lanes, and lanes past the computed
    # ones must not hold garbage (subnormal garbage made whole runs 6x slower)
    BLK = np.zeros((0 if scalar_physics else nblocks, NROW * W))
    n_rec = 0
    status = STATUS_RUNNING
    for step in range(n_steps):
        k = k0 + step
        t = k * dt_ctrl
        # sensors: noise, bias and outliers, quantization, at the measurement steps (held between)
        for i in nb.prange(n):
            if k % MEVERY[i] == 0:
                for j in range(12):
                    v = X[i, j]
                    if use_noise:
                        v = v + NOISE[step, i, j]
                    if use_sadd:
                        v = v + SADD[step, i, j]
                    q = QSTEP[i, j]
                    if q > 0.0:
                        v = np.rint(v / q) * q
                    MEAS[i, j] = v
        # each agent's mode: leader flag and altitude guidance of its working parameter row
        for i in nb.prange(n):
            md = MODE[step, i]
            PW[i, P_LEADER] = P[i, P_LEADER] if md == MODE_NORMAL else 0.0
            if md == MODE_LAND:  # descend at LAND[i, 0] m/s to LAND[i, 1] m, planar guidance held
                PW[i, P_ZCONST] = 1.0
                PW[i, P_ZD] = max(LAND[i, 1], GPM[i, 2] - LAND[i, 0] * dt_ctrl)
            else:
                PW[i, P_ZCONST] = P[i, P_ZCONST]
                PW[i, P_ZD] = P[i, P_ZD]
        # the ideal oracle: true derivatives of every agent under its held input
        if DER.shape[0] > 0:
            for i in nb.prange(n):
                if FROZEN[i] == 0:
                    true_derivs(X[i], U[i], P[i, P_M], P[i, P_IXX], P[i, P_IYY], P[i, P_IZZ], P[i, P_G], DER[i])
        # the messages of this period (the same period's measurements: no link delay)
        for i in nb.prange(n):
            agent_message(MEAS[i], MRING[k % n_mring, i])
        # each agent's step on what it may know
        for c in nb.prange(nchunks):
            box = INBOX[c]
            dbox = INDER[c]
            ebox = ESTBOX[c]
            abox = AGEBOX[c]
            for i in range(c * CTRL_CHUNK, min(n, (c + 1) * CTRL_CHUNK)):
                md = MODE[step, i]
                if FROZEN[i] == 0 and md == MODE_FALL:  # no thrust, no torques
                    for q in range(4):
                        U[i, q] = 0.0
                elif FROZEN[i] == 0:
                    s = indptr[i]
                    e = indptr[i + 1]
                    ideal = need_der and P[i, P_FF] == FF_IDEAL
                    for jj in range(s, e):
                        j = indices[jj]
                        r = jj - s
                        age = AGE[step, jj] if md == MODE_NORMAL else -1  # holding / landing: no neighbour used
                        if age >= 0:
                            slot_m = (k - age) % n_mring
                            for q in range(MSG_LEN):
                                box[r, q] = MRING[slot_m, j, q]
                        for a in range(3):
                            box[r, NB_OFF + a] = P[j, P_OFF + a]  # d_j0, known to i from the formation
                        box[r, NB_AGE] = age
                        if ideal:
                            for o in range(5):
                                for a in range(3):
                                    dbox[r, o, a] = DER[j, o, a]
                    dist = P[i, P_FF] == FF_DISTRIBUTED
                    if dist:  # the neighbours' estimates over the same links, d + link age periods late
                        d = int(P[i, P_EDELAY])
                        drop = P[i, P_STALE] == STALE_DROP
                        for jj in range(s, e):
                            r = jj - s
                            la = int(box[r, NB_AGE])
                            if SRC[jj] != 0 and la >= 0 and not (drop and la > 0) and k >= d + la:
                                j = indices[jj]
                                abox[r] = d + la
                                slot = (k - d - la) % n_ring
                                for a in range(XI.shape[1]):
                                    for o in range(XI.shape[2]):
                                        ebox[r, a, o] = RING[slot, j, a, o]
                            else:
                                abox[r] = -1
                    ridx = int(P[i, P_REF])
                    agent_step_faults_inline(
                        t,
                        k,
                        MEAS[i],
                        box[: e - s],
                        REF[ridx, k],
                        PW[i],
                        AD[i],
                        BD[i],
                        Z[i],
                        dbox[: e - s] if ideal else dbox[:0],
                        U[i],
                        MSGOUT[i],
                        GP[i],
                        FF[i],
                        ZREC[i],
                        XI[i],
                        ebox[: e - s] if dist else ebox[:0],
                        abox[: e - s] if dist else abox[:0],
                        PHI[ridx],
                        RING[k % n_ring, i],
                    )
        if (k - rec_start) % rec_every == 0 and k >= rec_start:
            r = n_rec
            for i in nb.prange(n):
                if FROZEN[i] != 0:
                    for j in range(12):
                        REC_X[r, i, j] = np.nan
                    for j in range(4):
                        REC_U[r, i, j] = np.nan
                    for j in range(3):
                        REC_GP[r, i, j] = np.nan
                    if rec_est:
                        for o in range(4):
                            for a in range(3):
                                REC_FF[r, i, o, a] = np.nan
                        for a in range(3):
                            for o in range(5):
                                REC_Z[r, i, a, o] = np.nan
                else:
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
        if PL.shape[0] > 0:  # the rotor plant (issue 14): a team-wide choice, sim/_plant.py (as in _driver)
            for i in nb.prange(n):
                if FROZEN[i] == 0:
                    rk4_plant(X, XR, U, PL, WIND, step, i, dt, nsub, SAT)
                    if MODE[step, i] != MODE_FALL:  # a fallen agent is out of the checks
                        check_agent(X, i, tilt_cos_min, FAIL)
        elif scalar_physics:
            for i in nb.prange(n):
                if FROZEN[i] == 0:
                    rk4_scalar(X, U, i, P[i, P_M], P[i, P_IXX], P[i, P_IYY], P[i, P_IZZ], P[i, P_G], dt, nsub)
                    if MODE[step, i] != MODE_FALL:  # a fallen agent is out of the checks
                        check_agent(X, i, tilt_cos_min, FAIL)
        else:
            # in blocks of W agents (structure of arrays, vectorized across the lanes)
            for b in nb.prange(nblocks):
                B = BLK[b]
                i0, nreal, ncomp = lanes(n, b)
                gather_block(B, X, U, P, i0, nreal, ncomp, FROZEN)
                rk4_block(B, dt, nsub, ncomp)
                for l in range(nreal):
                    if FROZEN[i0 + l] == 0:
                        for j in range(12):
                            X[i0 + l, j] = B[(R_X + j) * W + l]
                        if MODE[step, i0 + l] != MODE_FALL:
                            check_agent(X, i0 + l, tilt_cos_min, FAIL)
        for i in range(n):
            if FAIL[i] != 0 and FROZEN[i] == 0:
                status = FAIL[i]
        if status != STATUS_RUNNING:
            return status, step + 1, n_rec
    return status, n_steps, n_rec


advance_faults_serial = nb.njit(**NUMBA_OPTS)(named_copy(_advance_faults_impl, "advance_faults_serial"))
advance_faults_parallel = nb.njit(parallel=True, **NUMBA_OPTS)(named_copy(_advance_faults_impl, "advance_faults_parallel"))
