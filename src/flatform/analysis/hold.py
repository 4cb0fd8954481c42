"""The exact law's zero-order-hold nonlinearity along the reference (first-order perturbation).

The linear models (:mod:`.model`, :func:`flatform.estimation.team_model`) take each agent's
horizontal axis as the chain ``X'''' = v`` with ``v`` held over the control period. The exact
law (14)-(15) makes ``X^(4) = v`` only at the sample instant: it holds the thrust (10) and the
torques (12), and while the attitude turns over the period the flat map's ``A(Theta)``,
``zeta`` and the thrust direction move, so the true ``X^(4)`` drifts. The drift is first
order in the period T (measured: the harmonics of the error it makes halve with T) and on a
circle flown at constant yaw it depends on the direction of the tilt in the body frame, so
it adds harmonics ``-1`` and ``3`` (in ``X + iY``) to the ``+1`` of the linear model.

Route (independent of the simulator's kernel and its RK4): along the reference, one held
period at a time,

* the state on the reference at ``t_k``: the flat map (A1)-(A4) (:func:`flatform.flatmap.flat_to_state`);
* the law's inputs there with the exact feedforward (the numpy law,
  :class:`flatform.control.flatness.FlatnessController`, the scenario's ``estimator.hold``);
* the exact flow over ``[t_k, t_k + T]`` with the inputs held (scipy ``solve_ivp``, DOP853,
  ``rtol = 1e-12``, on :func:`flatform.vehicle.quadrotor_dynamics`);
* the law's own chain coordinates at ``t_k + T`` (``X, X', X'', X'''`` as eq. (14) reads
  them: (A2) and its derivative at the new state, with the altitude loop's ``vz, z3, z4``)
  minus the reference's: the one-period defect ``delta_nl(t_k)``;
* the linear chain's defect with the same feedforward,
  ``delta_lin = Phi_4 r(t_k) + Gamma_4 v_k - r(t_k + T)``.

``Delta = delta_nl - delta_lin`` is what the linear model misses. The error then obeys
``p(k+1) = A_cl p(k) + Delta(t_k) + (the linear model's inputs)`` to first order in the
error (the law linearizes exactly at the samples; the drift's dependence on the error is
second order), so ``Delta`` enters every agent's chain as an additive disturbance of the
team model. ``Delta(t)`` is a function of the reference's phase: it is fitted by harmonics
``m omega`` (``|m| <= 8``) and each passes through the team's chain block at
``z = exp(j m omega T)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.integrate

from .._generated.flatness_terms import flat_terms
from ..control.base import Guidance
from ..control.flatness import FlatnessController, altitude_law, yaw_law
from ..estimation import chain_model, team_model
from ..estimation.consensus import hold_weights
from ..flatmap import flat_to_state
from ..scenario import BuiltScenario
from ..vehicle import quadrotor_dynamics

__all__ = ["HARMONICS", "chain_defects", "fit_harmonics", "hold_defect_harmonics", "predicted_steady_error"]

#: harmonics m omega fitted to the defect and the reference, m = -HARMONICS..HARMONICS
HARMONICS = 8
#: at most this many sample instants are integrated for the fit
MAX_FIT_SAMPLES = 2000
#: defects kept for reuse (a design search varies what they do not depend on)
_CACHE: dict[str, dict[str, Any]] = {}
_CACHE_SIZE = 32


def _window(sc: Any, omega: float, start: float | None = None) -> np.ndarray:
    """Sample instants of the fitting window: two periods 2 pi / omega from ``start`` (default
    ``sim.settle_time``), on the control grid, at most MAX_FIT_SAMPLES evenly spread."""
    T = float(sc.sim.control_period)
    t0 = float(sc.sim.settle_time if start is None else start)
    span = 2.0 * (2.0 * math.pi / omega)
    n = max(16, min(MAX_FIT_SAMPLES, int(math.ceil(span / T))))
    return t0 + T * np.round(np.linspace(0.0, span / T, n, endpoint=False))


def chain_defects(built: BuiltScenario, times: np.ndarray, n_orders: int, agent: int = 0) -> dict[str, np.ndarray]:
    """One-period defects of the exact law along the reference: nonlinear flow and linear chain.

    Parameters
    ----------
    built : BuiltScenario
        The plan (reference, vehicles, gains, offsets, ``sim.control_period``,
        ``estimator.hold``, ``formation.altitude_guidance``).
    times : ndarray, shape (n,)
        Sample instants t_k, s.
    n_orders : int
        Orders of r fed to the hold (the estimator's ``n_o``; ``hold = "mean"`` uses orders 4..n_o-1).
    agent : int
        Whose vehicle, gains and yaw guidance (leaders track the reference's yaw, followers
        ``team.initial.yaw``).

    Returns
    -------
    dict
        ``nonlinear`` and ``linear``: ndarray, shape (n, 2, 4), the defect of
        ``[X, X', X'', X''']`` (m, m/s, m/s^2, m/s^3) per horizontal axis (X, Y) at
        ``t_k + T``, with the exact flow and with the chain ``X'''' = v`` held.
    """
    sc = built.scenario
    T = float(sc.sim.control_period)
    p = built.vehicles[agent]
    gains = built.gains[agent] if isinstance(built.gains, (list, tuple)) else built.gains
    t = np.asarray(times, dtype=float)
    n = t.size
    ts = np.concatenate([t, t + T])
    n_o = max(int(n_orders), 5)
    flat = np.array(built.reference.evaluate(ts, order=n_o - 1), dtype=float)  # (2n, n_o, 4)
    if sc.formation.altitude_guidance == "constant":  # sec. 4: Z^d = r_Z(0) + d_i0^Z, no Z feedforward
        flat[:, 0, 2] = float(built.reference.evaluate(np.array([0.0]), order=0)[0, 0, 2])
        flat[:, 1:, 2] = 0.0
    if not bool(built.topology.is_leader[agent]):
        flat[:, 0, 3] = float(sc.team.initial.yaw)
        flat[:, 1:, 3] = 0.0
    x, _ = flat_to_state(flat[:, :5, :], p.mass, p.inertia, p.gravity)  # (A1)-(A4)
    S = hold_weights(n_o, T, sc.estimator.hold)  # the fed-forward orders 0..4 (estimation.feedforward_orders)
    ffo = np.einsum("ko,tox->tkx", S, flat[:, :, :3])  # (2n, 5, 3)
    ff = np.ascontiguousarray(ffo[:, 1:5, :])
    pos, yaw = flat[:, 0, :3], flat[:, :3, 3]
    ctl = FlatnessController(p, gains, "exact", n_agents=n)
    u = ctl.update(0.0, x[:n], Guidance(pos[:n], ff[:n], yaw[:n]))  # (10), (14)-(15), (12) at the reference state

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return quadrotor_dynamics(0.0, y.reshape(n, 12), u, p).ravel()  # eq. (3), inputs held

    sol = scipy.integrate.solve_ivp(rhs, (0.0, T), x[:n].ravel(), method="DOP853", rtol=1e-12, atol=1e-15)
    x1 = sol.y[:, -1].reshape(n, 12)
    g = np.full(n, p.gravity)
    _, vz, z3, z4 = altitude_law(x1, pos[n:, 2], ff[n:, :, 2], gains.kz, np.full(n, p.mass), g)  # eq. (10) at t_k + T
    psidd = yaw_law(x1, yaw[n:], gains.kpsi)
    ax, ay, jx, jy, *_ = flat_terms(x1[:, 6], x1[:, 7], x1[:, 8], x1[:, 9], x1[:, 10], x1[:, 11], psidd, vz + g, z3, z4)  # (A2), eq. (14)
    own = np.stack([np.stack([x1[:, 0], x1[:, 3], ax, jx], -1), np.stack([x1[:, 1], x1[:, 4], ay, jy], -1)], 1)
    r0 = np.transpose(flat[:n, :4, :2], (0, 2, 1))  # (n, 2, 4)
    r1 = np.transpose(flat[n:, :4, :2], (0, 2, 1))
    out = {"nonlinear": own - r1}
    lin = []
    for a, k in enumerate((gains.kx, gains.ky)):
        ch = chain_model(k, T)
        lin.append(r0[:, a] @ ch["Phi"].T + ffo[:n, 4, a][:, None] * ch["Gamma"][:, 0] - r1[:, a])  # ZOH chain, v = ff4
    out["linear"] = np.stack(lin, 1)
    return out


def fit_harmonics(times: np.ndarray, values: np.ndarray, omega: float, harmonics: int = HARMONICS) -> tuple[np.ndarray, float]:
    """Least-squares Fourier coefficients of a real signal at ``m omega``, ``|m| <= harmonics``.

    Parameters
    ----------
    times : ndarray, shape (n,)
        s.
    values : ndarray, shape (n, ...)
        Real samples.
    omega : float
        Fundamental, rad/s (> 0).
    harmonics : int
        Largest |m|.

    Returns
    -------
    coeffs : ndarray, complex, shape (2 harmonics + 1, ...)
        ``values(t) ~ sum_m coeffs[m + harmonics] exp(j m omega t)`` (conjugate-symmetric in m).
    residual : float
        ``||values - fit|| / ||values||`` (0 for a zero signal).
    """
    t = np.asarray(times, dtype=float)
    v = np.asarray(values, dtype=float)
    ms = np.arange(-harmonics, harmonics + 1)
    M = np.exp(1j * np.outer(t, ms * omega))
    flat = v.reshape(v.shape[0], -1)
    # least squares by the normal equations: the Gram matrix is ~ n I over whole periods (small, well conditioned)
    c = np.linalg.solve(M.conj().T @ M, M.conj().T @ flat)
    nv = float(np.linalg.norm(flat))
    res = float(np.linalg.norm(flat - (M @ c).real) / nv) if nv > 0 else 0.0
    return c.reshape((ms.size,) + v.shape[1:]), res


def hold_defect_harmonics(built: BuiltScenario, omega: float, n_orders: int, start: float | None = None) -> dict[str, Any]:
    """The nonlinear part of the one-period defect, ``Delta = delta_nl - delta_lin``, by harmonics.

    Parameters
    ----------
    built : BuiltScenario
        The plan.
    omega : float
        The reference's fundamental, rad/s (> 0).
    n_orders : int
        The estimator's ``n_o`` (orders the hold uses).
    start : float, optional
        Start of the fitting window, s (default ``sim.settle_time``); the window is two periods
        ``2 pi / omega`` long, sampled at the control period (at most ``MAX_FIT_SAMPLES``
        instants, evenly spread).

    Returns
    -------
    dict
        ``m`` (ndarray (2H+1,) int), ``delta`` (complex, (2H+1, 2, 4): harmonics of Delta per
        axis and chain order), ``reference`` (complex, (2H+1, 2): harmonics of r_X, r_Y on the
        same window), ``residual`` (relative misfit of the defect's fit, the worse of the two
        defects), ``reference_residual``, ``window_s`` ([t0, t1]), ``n_samples``, ``agent``
        (the first leader, whose vehicle and yaw guidance stand for every agent's: the
        defect does not depend on the offset d_i0; a team whose vehicles differ, or whose
        followers' ``team.initial.yaw`` differs from the reference's yaw, is approximated).
        Cached on what it depends on (reference, vehicle, gains, yaw, period, window, hold,
        orders), not on the graph or the estimator's gain: treat the arrays as read-only.
    """
    sc = built.scenario
    T = float(sc.sim.control_period)
    t0 = float(sc.sim.settle_time if start is None else start)
    lead = int(built.topology.leaders[0])
    # what the defect depends on (not the graph, the estimator's gain or weighting): a design search reuses it
    key = repr((sc.reference.model_dump(), built.vehicles[lead], built.gains, sc.team.initial.yaw, T, t0, sc.estimator.hold, int(n_orders)))
    key += repr((sc.formation.altitude_guidance, float(omega)))
    if key in _CACHE:
        return _CACHE[key]
    times = _window(sc, omega, t0)
    n = times.size
    d = chain_defects(built, times, n_orders, agent=lead)
    cd, res_d = fit_harmonics(times, d["nonlinear"] - d["linear"], omega)
    _, res_nl = fit_harmonics(times, d["nonlinear"], omega)
    ref = np.array(built.reference.evaluate(times, order=0), dtype=float)[:, 0, :2]
    cr, res_r = fit_harmonics(times, ref - ref.mean(axis=0), omega)
    out = {
        "m": np.arange(-HARMONICS, HARMONICS + 1),
        "delta": cd,
        "reference": cr,
        "residual": max(res_d, res_nl),
        "reference_residual": res_r,
        "window_s": [float(times[0]), float(times[-1] + T)],
        "n_samples": int(n),
        "agent": lead,
    }
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = out
    return out


def predicted_steady_error(built: BuiltScenario, axes: dict[str, tuple[Any, tuple[float, ...]]], omega: float, include_hold: bool) -> dict[str, Any]:
    """Steady formation error per agent: the linear team model plus the hold nonlinearity.

    ``e_i(t) = sum_m [H_i(m omega) r_m + G_i(m omega) Delta_m] exp(j m omega t)`` per horizontal
    axis, ``H`` the team's response to the reference (:func:`flatform.estimation.team_model`:
    estimator network and chains), ``G`` the chain block's response to the per-period defect
    Delta (:func:`hold_defect_harmonics`); the RMS over time of the planar norm is
    ``sqrt(sum_axes sum_m |.|^2)``.

    Parameters
    ----------
    built : BuiltScenario
        The plan.
    axes : dict
        ``{"x": (EstimatorConfig, gains), "y": (...)}`` (``"y"`` defaults to ``"x"``'s).
    omega : float
        The reference's fundamental, rad/s (> 0).
    include_hold : bool
        Add the exact law's hold nonlinearity (False: the linear model alone).

    Returns
    -------
    dict
        ``per_agent_m`` (RMS of ``|X_i - r - d_i0|``, m), ``linear_per_agent_m`` (the linear
        model alone), ``hold`` (None or {``per_agent_m``: the hold term alone,
        ``harmonics_m``: {m: amplitude of the worst agent's ``X + iY`` error at m omega},
        ``residual``, ``window_s``, ``n_samples``}), ``reference_residual`` (misfit of r by
        the harmonics; above 1e-3 the reference is not periodic at omega).
    """
    sc = built.scenario
    topo = built.topology
    n = topo.n_agents
    hold, guidance = sc.estimator.hold, sc.feedforward.resolved_guidance
    cfg_x = axes["x"][0]
    times = _window(sc, omega)
    ref = np.array(built.reference.evaluate(times, order=0), dtype=float)[:, 0, :2]
    cr, res_r = fit_harmonics(times, ref - ref.mean(axis=0), omega)
    ms = np.arange(-HARMONICS, HARMONICS + 1)
    periodic = res_r < 1e-3  # otherwise the caller keeps the linear model at the dominant frequency
    hd = hold_defect_harmonics(built, omega, cfg_x.n_orders) if include_hold and periodic else None
    e_lin = np.zeros((2, ms.size, n), complex)
    e_hold = np.zeros((2, ms.size, n), complex)
    H = int(ms.max())
    groups: dict[int, list[int]] = {}  # axes with the same (config, gains) share the solves
    pairs = [axes.get(name, axes["x"]) for name in ("x", "y")]
    for a in range(2):
        k = next((b for b in groups if pairs[b][0] == pairs[a][0] and tuple(pairs[b][1]) == tuple(pairs[a][1])), a)
        groups.setdefault(k, []).append(a)
    for k, ax in groups.items():
        cfg, gains = pairs[k]
        tm = team_model(topo, cfg, gains, hold, guidance)
        A, B, Ce, De, N = tm["A"], tm["B"], tm["Ce"], tm["De"], tm["n_est"]
        Ach = A[N:, N:]  # the chains' block: the estimator does not see Delta (block triangular)
        scale_r = float(np.max(np.abs(cr[:, ax]))) if cr.size else 0.0
        scale_d = float(np.max(np.abs(hd["delta"][:, ax]))) if hd is not None else 0.0
        if hd is not None:  # a constant defect (m = 0); a constant reference gives no error
            x = np.linalg.solve(np.eye(4 * n) - Ach, np.tile(hd["delta"][H, ax].T, (n, 1)))
            e_hold[ax, H] = x[0::4].T
        for m in range(1, H + 1):  # real signals and systems: the coefficient at -m is the conjugate of that at m
            j, jn = H + m, H - m
            w = float(m) * omega
            z = np.exp(1j * w * cfg.period)
            if np.max(np.abs(cr[j, ax])) > 1e-9 * scale_r:
                s = (1j * w) ** np.arange(cfg.n_orders)
                x = np.linalg.solve(z * np.eye(A.shape[0]) - A, B @ s)
                hr = Ce @ x + De @ s  # (n,) per unit reference
                e_lin[ax, j] = cr[j, ax][:, None] * hr[None, :]
                e_lin[ax, jn] = np.conj(e_lin[ax, j])
            if hd is not None and np.max(np.abs(hd["delta"][j, ax])) > 1e-9 * scale_d:
                x = np.linalg.solve(z * np.eye(4 * n) - Ach, np.tile(hd["delta"][j, ax].T, (n, 1)))  # (4n, n_axes)
                e_hold[ax, j] = x[0::4].T
                e_hold[ax, jn] = np.conj(e_hold[ax, j])
    rms = lambda e: np.sqrt(np.sum(np.abs(e) ** 2, axis=(0, 1)))  # noqa: E731
    out: dict[str, Any] = {
        "per_agent_m": [float(v) for v in rms(e_lin + e_hold)],
        "linear_per_agent_m": [float(v) for v in rms(e_lin)],
        "reference_residual": float(res_r),
        "hold": None,
    }
    if hd is not None:
        a0 = int(np.argmax(rms(e_lin + e_hold)))
        ec = (e_lin + e_hold)[0, :, a0] + 1j * (e_lin + e_hold)[1, :, a0]  # X + iY of the worst agent
        out["hold"] = {
            "per_agent_m": [float(v) for v in rms(e_hold)],
            "harmonics_m": {int(m): float(abs(ec[j])) for j, m in enumerate(ms)},
            "residual": hd["residual"],
            "window_s": hd["window_s"],
            "n_samples": hd["n_samples"],
        }
    return out
