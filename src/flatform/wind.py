"""Wind fields: constant wind, a 1-cosine discrete gust and Dryden turbulence.

The wind is a world-frame air velocity ``w`` (m/s, Z up) seen by each agent; the plant's drag
acts on the air-relative velocity ``v - w``. It is sampled at the start of every control
period and held over that period's physics substeps (the sensor noise has the same rule).

Kinds (``wind.kind`` of a scenario, :mod:`flatform.scenario.wind_model`):

``none``      no wind (the default)
``constant``  ``w = mean``
``gust``      ``w = mean + A/2 (1 - cos(2 pi (t - t0) / D))`` for ``t0 <= t <= t0 + D``, else
              ``mean``: the full 1-cosine pulse (the MIL-F-8785C discrete gust, sec. 3.7.5,
              whose ramp rises to A over D/2, used up and down as in CS-25.341), same for all agents
``dryden``    ``w = mean + R [u_g, v_g, w_g]``: Dryden turbulence, independent per agent

Dryden turbulence (MIL-F-8785C sec. 3.7.2 / MIL-HDBK-1797 sec. 3.7, low altitude h < 1000 ft).
From the altitude h and the wind speed W20 at 6 m (20 ft), with h in ft:

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2                       (length scales)
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4   (intensities)

and the forming filters (MIL-F-8785C; V the airspeed, the speed at which the frozen
turbulence is carried past the vehicle):

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + L_u s / V)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) L_v s / V) / (1 + L_v s / V)^2      (w alike)

driven by unit white noise, so that the one-sided PSD (per rad/s) of each component is

    Phi_u(om) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u om / V)^2)
    Phi_v(om) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v om / V)^2) / (1 + (L_v om / V)^2)^2

with integral sigma^2. MIL-HDBK-1797 writes the same filters with 2 L_v, 2 L_w and halves the
lengths (L_u = 2 L_v, L_w = h / 2): the filters are identical. RotorPy's ``DrydenWind``
(``rotorpy/wind/dryden_utils.py``) uses the MIL-HDBK-1797 filter form with the MIL-F-8785C
lengths, so its v and w filters have twice our length scale; its u filter has the second-order
v/w form instead of the first-order one; it takes V = 1 m/s and the intensities directly; it
discretizes with Tustin and drives the filter with uniform(-1, 1) samples not scaled by the
step (the variance depends on dt). ``tests/test_wind.py`` checks the forms that agree.

Discretization. Each filter is put in state space (``scipy.signal.tf2ss``); its sampled
process at the control period T is reproduced exactly: ``x[k+1] = Ad x[k] + e[k]``,
``Ad = exp(A T)`` (``scipy.signal.cont2discrete``, zero-order hold), ``e[k] ~ N(0, Qd)`` with
``Qd = int_0^T exp(A s) B q B' exp(A' s) ds`` (Van Loan's matrix exponential, q = pi, the
intensity of a white noise of one-sided PSD 1 per rad/s), ``x[0]`` drawn from the stationary
covariance (the continuous Lyapunov equation): the samples have the statistics of the
continuous Dryden process at the sampling instants, with no start-up transient.

The turbulence axes: u along the mean wind's horizontal direction (world X when there is no
horizontal mean wind), v horizontal and to its left, w up.

Randomness. :class:`WindField` draws from ``numpy.random.default_rng([seed, 3])`` (stream 3
of the seed; the sensor noise uses stream 2), one standard normal block of shape
``(n_steps, n_agents, 5)`` per call in time order, so the samples do not depend on how the run
is split into chunks, and agent i's turbulence uses only its own draws: the agents' streams
are independent (they depend on the team size, not on the other agents' values).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .errors import ParameterError

__all__ = [
    "WIND_KINDS",
    "FT",
    "dryden_scales",
    "dryden_filters",
    "dryden_psd",
    "DrydenDiscrete",
    "dryden_discrete",
    "gust_profile",
    "turbulence_axes",
    "dryden_parameters",
    "WindField",
]

#: the wind kinds
WIND_KINDS = ("none", "constant", "gust", "dryden")
#: one foot, m
FT = 0.3048
#: the low-altitude model's range of altitudes (MIL-F-8785C 3.7.2.1: 10 ft < h < 1000 ft), m
LOW_ALTITUDE_RANGE_M = (10 * FT, 1000 * FT)
#: the stream of a seed the wind draws from (``default_rng([seed, WIND_STREAM])``)
WIND_STREAM = 3


def dryden_scales(altitude: float, speed_6m: float) -> tuple[np.ndarray, np.ndarray]:
    """Length scales and intensities of low-altitude Dryden turbulence (MIL-F-8785C 3.7.2.3).

    Parameters
    ----------
    altitude : float
        h above ground, m (the formulas are the handbook's for 10 ft < h < 1000 ft; a lower
        altitude is clamped to 10 ft, as the handbook's figures do).
    speed_6m : float
        W20, the mean wind speed at 6 m (20 ft), m/s.

    Returns
    -------
    L : ndarray, shape (3,)
        (L_u, L_v, L_w), m.
    sigma : ndarray, shape (3,)
        (sigma_u, sigma_v, sigma_w), m/s.
    """
    if not (math.isfinite(altitude) and altitude > 0):
        raise ParameterError(f"altitude = {altitude!r} must be a positive number of metres", field="altitude", value=altitude)
    if not (math.isfinite(speed_6m) and speed_6m >= 0):
        raise ParameterError(f"speed_6m = {speed_6m!r} must be a speed >= 0 (m/s)", field="speed_6m", value=speed_6m)
    h_ft = max(altitude, LOW_ALTITUDE_RANGE_M[0]) / FT
    base = 0.177 + 0.000823 * h_ft
    L_uv = h_ft / base**1.2 * FT  # MIL-F-8785C: L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (ft)
    L_w = h_ft * FT  # L_w = h
    s_w = 0.1 * speed_6m  # sigma_w = 0.1 W20
    s_uv = s_w / base**0.4  # sigma_u / sigma_w = sigma_v / sigma_w = 1 / (0.177 + 0.000823 h)^0.4
    return np.array([L_uv, L_uv, L_w]), np.array([s_uv, s_uv, s_w])


def dryden_filters(L: Any, sigma: Any, airspeed: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The Dryden forming filters H_u, H_v, H_w (MIL-F-8785C) as transfer functions.

    Parameters
    ----------
    L : array_like, shape (3,)
        Length scales (L_u, L_v, L_w), m.
    sigma : array_like, shape (3,)
        Intensities (sigma_u, sigma_v, sigma_w), m/s.
    airspeed : float
        V, m/s.

    Returns
    -------
    list of (num, den)
        Three ``(num, den)`` pairs of polynomial coefficients in s, highest power first
        (``scipy.signal`` order), for unit white noise (one-sided PSD 1 per rad/s) in and m/s out.
    """
    L = np.asarray(L, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    V = float(airspeed)
    if not (math.isfinite(V) and V > 0):
        raise ParameterError(f"airspeed = {V!r} must be a positive speed (m/s)", field="airspeed", value=V)
    for name, arr in (("L", L), ("sigma", sigma)):
        if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or (name == "L" and np.any(arr <= 0)):
            raise ParameterError(
                f"{name} = {arr.tolist()} must be three {'positive' if name == 'L' else 'non-negative'} numbers", field=name, value=arr.tolist()
            )
    out = []
    tu = L[0] / V
    out.append((np.array([sigma[0] * math.sqrt(2 * L[0] / (math.pi * V))]), np.array([tu, 1.0])))  # H_u
    for c in (1, 2):
        tc = L[c] / V
        g = sigma[c] * math.sqrt(L[c] / (math.pi * V))
        out.append((g * np.array([math.sqrt(3) * tc, 1.0]), np.array([tc * tc, 2 * tc, 1.0])))  # H_v, H_w: (1 + sqrt3 tc s)/(1 + tc s)^2
    return out


def dryden_psd(omega: Any, L: Any, sigma: Any, airspeed: float) -> np.ndarray:
    """One-sided power spectral densities of the Dryden components (MIL-F-8785C).

    Parameters
    ----------
    omega : array_like, shape (m,)
        Angular frequencies, rad/s.
    L, sigma : array_like, shape (3,)
        Length scales (m) and intensities (m/s) of u, v, w.
    airspeed : float
        V, m/s.

    Returns
    -------
    ndarray, shape (m, 3)
        Phi_u, Phi_v, Phi_w in (m/s)^2 per rad/s (integral over [0, inf) = sigma^2).
    """
    om = np.asarray(omega, dtype=float)[:, None]
    L = np.asarray(L, dtype=float)[None, :]
    s2 = np.asarray(sigma, dtype=float)[None, :] ** 2
    x2 = (L * om / airspeed) ** 2
    lon = s2 * 2 * L / (math.pi * airspeed) / (1 + x2)
    lat = s2 * L / (math.pi * airspeed) * (1 + 3 * x2) / (1 + x2) ** 2
    return np.concatenate([lon[:, :1], lat[:, 1:]], axis=1)


class DrydenDiscrete(NamedTuple):
    """The exact sampled Dryden process of :func:`dryden_discrete` (5 states: u 1, v 2, w 2)."""

    Ad: np.ndarray  #: (5, 5) block-diagonal state transition over one period
    Lq: np.ndarray  #: (5, 5) a square root of the period's noise covariance Qd (Lq Lq' = Qd)
    C: np.ndarray  #: (3, 5) output map to (u, v, w), m/s
    L0: np.ndarray  #: (5, 5) a square root of the stationary state covariance
    Qd: np.ndarray  #: (5, 5) the period's noise covariance
    P: np.ndarray  #: (5, 5) the stationary state covariance


def _sqrt_psd(M: np.ndarray) -> np.ndarray:
    """A square root S (S S' = M) of a symmetric positive semi-definite matrix (eigen-decomposition)."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def dryden_discrete(L: Any, sigma: Any, airspeed: float, dt: float) -> DrydenDiscrete:
    """The Dryden filters' sampled process at period dt, exact (see the module docstring).

    Parameters
    ----------
    L, sigma : array_like, shape (3,)
        Length scales (m) and intensities (m/s) of u, v, w.
    airspeed : float
        V, m/s.
    dt : float
        Sampling period, s.

    Returns
    -------
    DrydenDiscrete
        Ad, Lq, C, L0 (and Qd, P) of the 5-state process.
    """
    import scipy.linalg as sla
    import scipy.signal as ss

    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r} must be a positive period (s)", field="dt", value=dt)
    q = math.pi  # white noise of one-sided PSD 1 per rad/s has intensity pi (E n(t) n(s) = pi delta(t - s))
    Ad = np.zeros((5, 5))
    Qd = np.zeros((5, 5))
    P = np.zeros((5, 5))
    C = np.zeros((3, 5))
    at = 0
    sig = np.asarray(sigma, dtype=float)
    # unit intensities in the state space, sigma in the output map (a zero sigma is a zero row, not a zero numerator)
    for c, (num, den) in enumerate(dryden_filters(L, np.ones(3), airspeed)):
        if not (sig.shape == (3,) and np.all(np.isfinite(sig)) and np.all(sig >= 0)):
            dryden_filters(L, sig, airspeed)  # raises, naming sigma
        A, B, Cc, D = ss.tf2ss(num, den)
        nx = A.shape[0]
        assert np.all(D == 0)  # strictly proper: the output is a state combination
        Adc = ss.cont2discrete((A, B, Cc, D), dt, method="zoh")[0]  # exp(A dt)
        # Van Loan (1978): expm([[-A, B q B'], [0, A']] dt) = [[., F12], [0, F22]], Qd = F22' F12
        M = np.zeros((2 * nx, 2 * nx))
        M[:nx, :nx] = -A
        M[:nx, nx:] = q * B @ B.T
        M[nx:, nx:] = A.T
        F = sla.expm(M * dt)
        Qc = F[nx:, nx:].T @ F[:nx, nx:]
        Pc = sla.solve_continuous_lyapunov(A, -q * B @ B.T)  # A P + P A' + B q B' = 0
        sl = slice(at, at + nx)
        Ad[sl, sl], Qd[sl, sl], P[sl, sl] = Adc, 0.5 * (Qc + Qc.T), 0.5 * (Pc + Pc.T)
        C[c, sl] = sig[c] * Cc[0]
        at += nx
    return DrydenDiscrete(Ad, _sqrt_psd(Qd), C, _sqrt_psd(P), Qd, P)


def gust_profile(t: Any, start: float, duration: float, amplitude: Any) -> np.ndarray:
    """The 1-cosine discrete gust: ``A/2 (1 - cos(2 pi (t - t0) / D))`` on [t0, t0 + D], else 0.

    Parameters
    ----------
    t : array_like, shape (m,)
        Times, s.
    start : float
        t0, s.
    duration : float
        D, the whole pulse (up and down), s.
    amplitude : array_like, shape (3,)
        A, the peak wind (world frame), m/s.

    Returns
    -------
    ndarray, shape (m, 3)
        m/s.
    """
    t = np.asarray(t, dtype=float)
    s = (t - start) / duration
    shape = np.where((s >= 0) & (s <= 1), 0.5 * (1 - np.cos(2 * math.pi * s)), 0.0)
    return shape[:, None] * np.asarray(amplitude, dtype=float)[None, :]


def turbulence_axes(mean: Any) -> np.ndarray:
    """World directions of the turbulence components u, v, w (columns).

    Parameters
    ----------
    mean : array_like, shape (3,)
        Mean wind, world frame, m/s.

    Returns
    -------
    ndarray, shape (3, 3)
        Columns: u along the mean wind's horizontal direction (X if it has none), v
        horizontal to its left, w = Z up.
    """
    m = np.asarray(mean, dtype=float)
    h = math.hypot(m[0], m[1])
    cx, cy = (m[0] / h, m[1] / h) if h > 0 else (1.0, 0.0)
    return np.array([[cx, -cy, 0.0], [cy, cx, 0.0], [0.0, 0.0, 1.0]])


class WindField:
    """The wind every agent of one run sees, sampled at the start of each control period.

    Parameters
    ----------
    model : object or None
        A ``wind`` section (:class:`flatform.scenario.wind_model.WindModel` or any object with
        its attributes: ``kind``, ``mean``, ``gust_start``, ``gust_duration``,
        ``gust_amplitude``, ``altitude``, ``speed_6m``, ``airspeed``, ``sigma``,
        ``length_scale``); None is no wind.
    n_agents : int
        Agents of the run.
    dt_ctrl : float
        Control period, s.
    seed : int
        The run's wind seed (stream :data:`WIND_STREAM` of it).

    Attributes
    ----------
    kind : str
    active : bool
        False for ``kind = "none"``.
    """

    def __init__(self, model: Any, n_agents: int, dt_ctrl: float, seed: int = 0) -> None:
        self.kind = "none" if model is None else str(model.kind)
        if self.kind not in WIND_KINDS:
            raise ParameterError(f"kind = {self.kind!r} is unknown; use one of {', '.join(map(repr, WIND_KINDS))}", field="kind", value=self.kind)
        self.active = self.kind != "none"
        self.n_agents = int(n_agents)
        self.dt_ctrl = float(dt_ctrl)
        self.mean = np.zeros(3) if model is None else np.asarray(model.mean, dtype=float)
        self._next = 0
        if self.kind == "gust":
            self.gust = (float(model.gust_start), float(model.gust_duration), np.asarray(model.gust_amplitude, dtype=float))
        if self.kind == "dryden":
            self.L, self.sigma, self.airspeed = dryden_parameters(model)
            self.discrete = dryden_discrete(self.L, self.sigma, self.airspeed, self.dt_ctrl)
            self.axes = turbulence_axes(self.mean)
            self._rng = np.random.default_rng([int(seed), WIND_STREAM])
            self._x = self._rng.standard_normal((self.n_agents, 5)) @ self.discrete.L0.T  # stationary start

    def samples(self, k0: int, n_steps: int) -> np.ndarray:
        """The wind at control steps k0 .. k0 + n_steps - 1 (called in order, chunk after chunk).

        Parameters
        ----------
        k0 : int
            First control step (the previous call's k0 + n_steps; 0 first).
        n_steps : int
            Control steps of this chunk.

        Returns
        -------
        ndarray, shape (n_steps, n_agents, 3)
            World-frame wind velocity, m/s, held over each step's physics substeps.
        """
        if k0 != self._next:
            raise ParameterError(f"k0 = {k0} but the wind field is at step {self._next}; call samples chunk after chunk, in order", field="k0", value=k0)
        self._next = k0 + n_steps
        out = np.empty((n_steps, self.n_agents, 3))
        out[:] = self.mean
        if self.kind == "gust":
            t = (k0 + np.arange(n_steps)) * self.dt_ctrl
            out += gust_profile(t, *self.gust)[:, None, :]
        elif self.kind == "dryden":
            d = self.discrete
            E = self._rng.standard_normal((n_steps, self.n_agents, 5)) @ d.Lq.T
            CW = self.axes @ d.C  # (3, 5): states -> world wind
            x = self._x
            for k in range(n_steps):
                out[k] += x @ CW.T
                x = x @ d.Ad.T + E[k]  # x[k+1] = Ad x[k] + e[k]
            self._x = x
        return out


def dryden_parameters(model: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """Length scales, intensities and airspeed of a ``wind`` section of kind ``dryden``.

    Parameters
    ----------
    model : object
        The section: ``altitude`` (m), ``speed_6m`` (m/s), ``mean`` (m/s), optional
        ``airspeed``, ``sigma``, ``length_scale`` overrides (None: from the handbook).

    Returns
    -------
    L : ndarray, shape (3,)
        m.
    sigma : ndarray, shape (3,)
        m/s.
    airspeed : float
        V, m/s: ``airspeed`` if given, else the mean wind's speed, else W20 (a hovering
        vehicle sees the turbulence carried past at the wind speed, Taylor's frozen field).
    """
    W20 = 0.0 if model.speed_6m is None else float(model.speed_6m)
    L, sigma = dryden_scales(float(model.altitude), W20)
    if model.length_scale is not None:
        L = np.asarray(model.length_scale, dtype=float)
    if model.sigma is not None:
        sigma = np.asarray(model.sigma, dtype=float)
    V = model.airspeed
    if V is None:
        V = float(np.linalg.norm(model.mean)) or W20
    return L, sigma, float(V)
