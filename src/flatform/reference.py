"""Reference formation trajectories r(t) = [r_X, r_Y, r_Z, r_psi] with analytic derivatives.

Section 4.1 of the paper gives the leader(s) a reference formation trajectory (RFT)
``r(t) = [r_X(t), r_Y(t), r_Z(t), r_psi(t)]``; every quadrotor ``i`` tracks ``r + d_i0``
(eq. 28).  The flatness-based controller (eq. 14) needs ``r`` up to the 4th derivative as
feedforward and the extended finite-time observer (eqs. 19-22, Theorem 1) assumes the
guidance vector is C^5, so every reference here returns derivatives 0..5 (or more)
analytically and states its smoothness class.

Classes
-------
Hover
    Constant position and yaw.
Circle
    Constant-speed circle; ``Circle.paper_simulation()`` is the sec. 5.1 RFT
    ``r(t) = [3 sin(0.1 t), 3 cos(0.1 t), 1, 0]`` reproduced bit for bit.
RampedCircle
    Circle whose tangential speed ramps smoothly from 0 to ``v_max`` (sec. 5.3 read as
    NOTES.md item 16 says); ``RampedCircle.paper_experiment()`` gives radius 2 m,
    1.3 m/s, mean ramp acceleration 0.1 m/s^2 (ramp duration 13 s).
Lemniscate
    Gerono figure-eight.
Helix
    Circle with constant climb rate.
MinimumSnap
    Piecewise degree-11 polynomial through waypoints minimizing the integral of the
    squared snap (equality-constrained QP solved through its KKT system).
CsvReference
    Degree-7 smoothing B-spline through sampled data (file or array).

Every class satisfies the :class:`Reference` protocol; :func:`reference_from_dict`
rebuilds any of them from its ``to_dict()`` output.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, ClassVar, Final, Protocol, runtime_checkable

import numpy as np
import scipy.linalg as sla
from scipy.interpolate import BSpline, make_interp_spline

from flatform.errors import TrajectoryError

__all__ = [
    "C_INFINITY",
    "REQUIRED_SMOOTHNESS",
    "Reference",
    "Hover",
    "Circle",
    "RampedCircle",
    "Lemniscate",
    "Helix",
    "MinimumSnap",
    "CsvReference",
    "reference_from_dict",
    "exp_i_derivatives",
    "smoothstep_coefficients",
]

#: Smoothness reported by references that are C^infinity (analytic in t).
C_INFINITY: Final[int] = 2**31 - 1

#: Smoothness the library needs: the observer's Theorem 1 assumes a C^5 guidance vector.
REQUIRED_SMOOTHNESS: Final[int] = 5


@runtime_checkable
class Reference(Protocol):
    """Contract of a reference formation trajectory (RFT) ``r(t)`` (section 4.1).

    Attributes
    ----------
    smoothness : int
        ``k`` such that ``r`` is of class C^k on the whole real line (``C_INFINITY`` for
        analytic references); the one documented exception is ``CsvReference`` with
        ``outside="hold"``, which is C^k on its data interval only.  The library requires ``smoothness >= 5``
        (``REQUIRED_SMOOTHNESS``): the feedforward of eq. (14) uses ``r^(4)`` and the
        observer's Theorem 1 assumes a C^5 signal.  Derivatives of order ``<= smoothness``
        returned by ``evaluate`` are continuous in ``t``; higher orders are returned as the
        piecewise-analytic one-sided value (right limit at a breakpoint) and may jump.
    duration : float or None
        Recommended end time of a simulation that starts at t = 0 (s), or ``None`` when
        the reference has no natural end (e.g. hover).

    Methods
    -------
    evaluate(t, order=5) -> ndarray, shape (*t.shape, order + 1, 4)
        ``t`` : array-like of float, any shape (a scalar gives shape ``(order + 1, 4)``),
        time in s, finite.  ``order`` : int >= 0.  Entry ``[..., k, :]`` is the k-th time
        derivative of ``[X, Y, Z, psi]`` at ``t`` in SI units (m/s^k for positions,
        rad/s^k for yaw).  float64, never squeezed, a new array owned by the caller.
        Invalid input raises ``flatform.errors.TrajectoryError``.
    to_dict() -> dict
        A JSON/TOML-able description (str, bool, int, float, lists thereof and nested
        dicts; no ``None`` values) with a ``"kind"`` key; ``reference_from_dict`` rebuilds
        an equivalent reference from it.
    """

    smoothness: int
    duration: float | None

    def evaluate(self, t: Any, order: int = 5) -> np.ndarray:
        """Derivatives 0..order of [X, Y, Z, psi] at t, shape (*t.shape, order + 1, 4)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description with a "kind" key."""
        ...


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def _float(cls: str, name: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool):
        raise TrajectoryError(f"{cls}.{name} = {value!r} is a bool; give a finite real number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TrajectoryError(
            f"{cls}.{name} = {value!r} is not a number; give a finite real number"
        ) from None
    if not math.isfinite(v):
        raise TrajectoryError(f"{cls}.{name} = {value!r} is not finite; give a finite real number")
    if positive and not v > 0.0:
        raise TrajectoryError(f"{cls}.{name} = {value!r} must be > 0")
    return v


def _vec3(cls: str, name: str, value: Any) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(
            f"{cls}.{name} = {value!r} is not numeric; give three finite numbers (X, Y, Z) in m"
        ) from None
    if arr.shape != (3,):
        raise TrajectoryError(
            f"{cls}.{name} = {value!r} has shape {arr.shape}; give three numbers (X, Y, Z) in m"
        )
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{cls}.{name} = {value!r} is not finite; give three finite numbers")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _as_times(t: Any) -> np.ndarray:
    try:
        arr = np.array(t, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrajectoryError(f"t = {t!r} is not numeric; give times in s as an array of floats") from None
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[0]
        raise TrajectoryError(f"t contains the non-finite value {bad!r}; every time must be finite (s)")
    return arr


def _check_order(order: Any) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise TrajectoryError(f"order = {order!r} must be a non-negative int (derivative order)")
    if order < 0:
        raise TrajectoryError(f"order = {order!r} must be >= 0 (derivative order)")
    return int(order)


class _Base:
    """Shared ``evaluate`` front end: validates ``t``/``order``, flattens, reshapes."""

    kind: ClassVar[str] = ""

    def evaluate(self, t: Any, order: int = 5) -> np.ndarray:
        """Derivatives 0..order of [X, Y, Z, psi] at times t.

        Parameters
        ----------
        t : array-like of float, any shape
            Times in s.
        order : int, optional
            Highest derivative order (default 5).

        Returns
        -------
        ndarray, shape (*t.shape, order + 1, 4)
            ``[..., k, :]`` is the k-th derivative of [X, Y, Z, psi] (m/s^k, rad/s^k).
        """
        if type(t) is np.ndarray and t.dtype == np.float64 and type(order) is int and order >= 0:
            tt = t.view()  # fast path: no copy, a read-only view; still checked for finite values
            tt.flags.writeable = False
            if not np.isfinite(tt).all():
                tt = _as_times(t)  # raises naming the bad value
        else:
            tt = _as_times(t)
        k = _check_order(order)
        out = self._evaluate(tt.reshape(-1), k)
        return np.ascontiguousarray(out.reshape(tt.shape + (k + 1, 4)), dtype=np.float64)

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:  # pragma: no cover
        # every concrete reference overrides this (the contract of the Reference protocol)
        raise TypeError(f"{type(self).__name__} must implement _evaluate(t, order)")


def _sin_cos_derivatives(theta: np.ndarray, w: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives 0..order of sin(theta) and cos(theta) for theta = w t + const.

    Returns arrays of shape (order + 1, N).  Uses the exact 4-cycle
    (sin, cos, -sin, -cos) so that order 0 is exactly ``np.sin(theta)``.
    """
    s, c = np.sin(theta), np.cos(theta)
    base = np.empty((4,) + theta.shape)  # the 4-cycle (sin, cos, -sin, -cos)
    base[0], base[1] = s, c
    np.negative(s, out=base[2])
    np.negative(c, out=base[3])
    k = np.arange(order + 1)
    wk = np.array([w**j for j in range(order + 1)]).reshape((-1,) + (1,) * theta.ndim)
    ds = base[k % 4] * wk  # w^0 * s is exactly s
    dc = base[(k + 1) % 4] * wk
    return ds, dc


def exp_i_derivatives(s: np.ndarray) -> np.ndarray:
    """Time derivatives of ``g(t) = exp(i s(t))`` from the derivatives of ``s`` (Faa di Bruno).

    Uses the recursion ``g' = i s' g`` differentiated with Leibniz' rule:
    ``g^(k+1) = sum_{j=0..k} C(k, j) (i s^(j+1)) g^(k-j)``.
    ``Re g^(k)`` and ``Im g^(k)`` are the k-th derivatives of ``cos s`` and ``sin s``.

    Parameters
    ----------
    s : ndarray, shape (K + 1, ...)
        ``s[j]`` is the j-th time derivative of the angle s(t) (rad/s^j).

    Returns
    -------
    ndarray of complex, shape (K + 1, ...)
        ``g[k]`` is the k-th time derivative of exp(i s(t)).
    """
    s = np.asarray(s, dtype=np.float64)
    K = s.shape[0] - 1
    g = np.empty(s.shape, dtype=np.complex128)
    g[0] = np.cos(s[0]) + 1j * np.sin(s[0])
    for k in range(K):
        acc = np.zeros(s.shape[1:], dtype=np.complex128)
        for j in range(k + 1):
            acc += math.comb(k, j) * (1j * s[j + 1]) * g[k - j]
        g[k + 1] = acc
    return g


def smoothstep_coefficients(n: int) -> np.ndarray:
    """Ascending power-basis coefficients of the order-n smoothstep polynomial S_n.

    ``S_n(x) = (2n+1)!/(n!)^2 * integral_0^x u^n (1-u)^n du`` (degree 2n+1) has
    ``S(0) = 0``, ``S(1) = 1`` and derivatives 1..n equal to zero at x = 0 and x = 1;
    ``S_n'(x) = (2n+1)!/(n!)^2 x^n (1-x)^n`` and ``S_n(x) + S_n(1-x) = 1``.

    Parameters
    ----------
    n : int
        Number of vanishing derivatives at each end (>= 0).

    Returns
    -------
    ndarray, shape (2n + 2,)
        Coefficients c with ``S_n(x) = sum_j c[j] x^j`` (computed exactly in rationals).
    """
    norm = Fraction(math.factorial(2 * n + 1), math.factorial(n) ** 2)
    c = [Fraction(0)] * (2 * n + 2)
    for j in range(n + 1):
        c[n + j + 1] = norm * math.comb(n, j) * (-1) ** j / (n + j + 1)
    return np.array([float(x) for x in c])


def _circle_out(n: int, order: int, center: tuple[float, float, float], yaw: float) -> np.ndarray:
    out = np.zeros((n, order + 1, 4))
    out[:, 0, 2] = center[2]
    out[:, 0, 3] = yaw
    return out


# --------------------------------------------------------------------------------------
# Hover
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hover(_Base):
    """Constant reference: hold ``position`` with heading ``yaw``.

    Parameters
    ----------
    position : tuple of 3 float, optional
        (X, Y, Z) in m, default (0, 0, 1).
    yaw : float, optional
        psi in rad, default 0.

    Notes
    -----
    C^infinity (``smoothness == C_INFINITY``); ``duration`` is None.
    """

    position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw: float = 0.0

    kind: ClassVar[str] = "hover"
    smoothness: ClassVar[int] = C_INFINITY

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec3("Hover", "position", self.position))
        object.__setattr__(self, "yaw", _float("Hover", "yaw", self.yaw))

    @property
    def duration(self) -> float | None:
        """None: a hover has no natural end."""
        return None

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.zeros((t.size, order + 1, 4))
        out[:, 0, :3] = self.position
        out[:, 0, 3] = self.yaw
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "hover"``)."""
        return {"kind": self.kind, "position": list(self.position), "yaw": self.yaw}


# --------------------------------------------------------------------------------------
# Circle
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Circle(_Base):
    """Constant-speed horizontal circle at constant altitude and yaw.

    Generic form (``paper_convention=False``)::

        X = cx + R cos(omega t + phase),  Y = cy + R sin(omega t + phase),  Z = cz

    Paper form (``paper_convention=True``, sec. 5.1)::

        X = cx + R sin(omega t + phase),  Y = cy + R cos(omega t + phase),  Z = cz

    which is clockwise seen from +Z for omega > 0.

    Parameters
    ----------
    radius : float
        R in m, > 0.
    omega : float
        Angular rate in rad/s (sign gives the direction; 0 gives a fixed point).
    center : tuple of 3 float, optional
        (cx, cy, cz) in m, default (0, 0, 1).
    phase : float, optional
        rad, default 0.
    yaw : float, optional
        Constant psi in rad, default 0.
    paper_convention : bool, optional
        Swap sin/cos as in the paper's r(t) (see above), default False.

    Notes
    -----
    C^infinity.  Speed ``R |omega|``, centripetal acceleration ``R omega^2``.
    ``duration`` is one period ``2 pi / |omega|`` (None if omega = 0).
    """

    radius: float
    omega: float
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    phase: float = 0.0
    yaw: float = 0.0
    paper_convention: bool = False

    kind: ClassVar[str] = "circle"
    smoothness: ClassVar[int] = C_INFINITY

    def __post_init__(self) -> None:
        n = "Circle"
        object.__setattr__(self, "radius", _float(n, "radius", self.radius, positive=True))
        object.__setattr__(self, "omega", _float(n, "omega", self.omega))
        object.__setattr__(self, "center", _vec3(n, "center", self.center))
        object.__setattr__(self, "phase", _float(n, "phase", self.phase))
        object.__setattr__(self, "yaw", _float(n, "yaw", self.yaw))
        if not isinstance(self.paper_convention, (bool, np.bool_)):
            raise TrajectoryError(
                f"Circle.paper_convention = {self.paper_convention!r} must be True or False"
            )
        object.__setattr__(self, "paper_convention", bool(self.paper_convention))

    @classmethod
    def paper_simulation(cls) -> Circle:
        """The sec. 5.1 RFT ``r(t) = [3 sin(0.1 t), 3 cos(0.1 t), 1, 0]`` (speed 0.3 m/s)."""
        return cls(radius=3.0, omega=0.1, center=(0.0, 0.0, 1.0), phase=0.0, yaw=0.0,
                   paper_convention=True)

    @property
    def speed(self) -> float:
        """Tangential speed R |omega| (m/s)."""
        return self.radius * abs(self.omega)

    @property
    def centripetal_accel(self) -> float:
        """Centripetal acceleration R omega^2 (m/s^2)."""
        return self.radius * self.omega**2

    @property
    def duration(self) -> float | None:
        """One period 2 pi / |omega| (s), None if omega = 0."""
        return 2.0 * math.pi / abs(self.omega) if self.omega != 0.0 else None

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        ds, dc = _sin_cos_derivatives(self.omega * t + self.phase, self.omega, order)
        if self.paper_convention:
            dc, ds = ds, dc  # X uses sin, Y uses cos
        out = _circle_out(t.size, order, self.center, self.yaw)
        out[:, :, 0] = (self.radius * dc).T
        out[:, :, 1] = (self.radius * ds).T
        out[:, 0, 0] += self.center[0]
        out[:, 0, 1] += self.center[1]
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "circle"``)."""
        return {"kind": self.kind, "radius": self.radius, "omega": self.omega,
                "center": list(self.center), "phase": self.phase, "yaw": self.yaw,
                "paper_convention": self.paper_convention}


# --------------------------------------------------------------------------------------
# RampedCircle
# --------------------------------------------------------------------------------------

#: Number of constant-speed laps after the ramp in RampedCircle.duration.
RAMPED_CIRCLE_LAPS: Final[float] = 3.0


@dataclass(frozen=True)
class RampedCircle(_Base):
    """Circle whose tangential speed ramps smoothly from 0 to ``v_max`` (sec. 5.3).

    The paper's "radius 2 m, maximum linear velocity 1.3 m/s, linear acceleration
    0.1 m/s^2" cannot describe one constant-speed circle (1.3 m/s on 2 m gives
    1.3^2/2 = 0.845 m/s^2 of centripetal acceleration); following NOTES.md item 16 it is
    read as a speed ramp::

        v(t) = v_max S_n(t / T_ramp)  for 0 <= t <= T_ramp,   T_ramp = v_max / accel
        v(t) = 0 for t < 0,  v_max for t > T_ramp
        s(t) = phase + (1 / R) integral_0^t v        (path angle, rad)
        X = cx + R cos s(t),  Y = cy + R sin s(t),  Z = cz,  psi = yaw

    with ``S_n`` the smoothstep of order ``n = smooth_order`` (see
    :func:`smoothstep_coefficients`).  The mean tangential acceleration over the ramp is
    ``accel``; its peak (at T_ramp/2) is ``accel (2n+1)!/(n!)^2 / 4^n``
    (``peak_tangential_accel``; 2.707 accel = 0.271 m/s^2 for n = 5).  The motion is
    counter-clockwise seen from +Z, starting at rest at angle ``phase``.

    Parameters
    ----------
    radius : float, optional
        R in m, > 0 (default 2.0).
    v_max : float, optional
        Cruise tangential speed in m/s, > 0 (default 1.3).
    accel : float, optional
        Mean tangential acceleration of the ramp in m/s^2, > 0 (default 0.1).
    center : tuple of 3 float, optional
        (cx, cy, cz) in m (default (0, 0, 1)).
    yaw : float, optional
        Constant psi in rad (default 0).
    smooth_order : int, optional
        n, the number of derivatives of v vanishing at both ramp ends (4..15, default 5).
    phase : float, optional
        Initial path angle in rad (default 0).

    Notes
    -----
    v is C^n, so the position is C^(n+1): ``smoothness == smooth_order + 1`` (C^6 by
    default).  The 7th derivative jumps at t = 0 and t = T_ramp.  ``duration`` is
    ``T_ramp + 3`` constant-speed laps (42.0 s for the paper numbers).
    """

    radius: float = 2.0
    v_max: float = 1.3
    accel: float = 0.1
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw: float = 0.0
    smooth_order: int = 5
    phase: float = 0.0

    kind: ClassVar[str] = "ramped_circle"

    _S: np.ndarray = field(init=False, repr=False, compare=False)
    _Sint: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = "RampedCircle"
        object.__setattr__(self, "radius", _float(n, "radius", self.radius, positive=True))
        object.__setattr__(self, "v_max", _float(n, "v_max", self.v_max, positive=True))
        object.__setattr__(self, "accel", _float(n, "accel", self.accel, positive=True))
        object.__setattr__(self, "center", _vec3(n, "center", self.center))
        object.__setattr__(self, "yaw", _float(n, "yaw", self.yaw))
        object.__setattr__(self, "phase", _float(n, "phase", self.phase))
        so = self.smooth_order
        if isinstance(so, bool) or not isinstance(so, (int, np.integer)) or not 4 <= so <= 15:
            raise TrajectoryError(
                f"RampedCircle.smooth_order = {so!r} must be an int in 4..15 "
                f"(position is C^(smooth_order+1); the library needs C^{REQUIRED_SMOOTHNESS})"
            )
        object.__setattr__(self, "smooth_order", int(so))
        S = smoothstep_coefficients(int(so))
        object.__setattr__(self, "_S", S)
        object.__setattr__(self, "_Sint", np.polynomial.polynomial.polyint(S))

    @classmethod
    def paper_experiment(cls) -> RampedCircle:
        """Sec. 5.3 reading: radius 2 m, v_max 1.3 m/s, mean ramp acceleration 0.1 m/s^2."""
        return cls(radius=2.0, v_max=1.3, accel=0.1, center=(0.0, 0.0, 1.0))

    @property
    def smoothness(self) -> int:
        """C^(smooth_order + 1)."""
        return self.smooth_order + 1

    @property
    def t_ramp(self) -> float:
        """Ramp duration v_max / accel (s)."""
        return self.v_max / self.accel

    @property
    def peak_tangential_accel(self) -> float:
        """Peak tangential acceleration accel (2n+1)!/(n!)^2 / 4^n at t = T_ramp / 2 (m/s^2)."""
        n = self.smooth_order
        return self.accel * math.factorial(2 * n + 1) / math.factorial(n) ** 2 / 4.0**n

    @property
    def centripetal_accel(self) -> float:
        """Centripetal acceleration at cruise, v_max^2 / R (m/s^2)."""
        return self.v_max**2 / self.radius

    @property
    def angular_rate(self) -> float:
        """Cruise angular rate v_max / R (rad/s)."""
        return self.v_max / self.radius

    @property
    def lap_time(self) -> float:
        """Duration of one cruise lap, 2 pi R / v_max (s)."""
        return 2.0 * math.pi * self.radius / self.v_max

    @property
    def duration(self) -> float:
        """T_ramp + 3 cruise laps (s)."""
        return self.t_ramp + RAMPED_CIRCLE_LAPS * self.lap_time

    def path_angle(self, t: np.ndarray, order: int) -> np.ndarray:
        """Derivatives 0..order of the path angle s(t) (rad/s^k), shape (order + 1, N).

        Parameters
        ----------
        t : array-like of float, shape (N,) (flattened otherwise)
            Times in s.
        order : int
            Highest derivative order.

        Returns
        -------
        ndarray, shape (order + 1, N)
            ``[j]`` is the j-th derivative of s (rad/s^j); s = phase for t <= 0.
        """
        P = np.polynomial.polynomial
        T = self.t_ramp
        w = self.v_max / self.radius
        t = _as_times(t).reshape(-1)
        order = _check_order(order)
        x = np.clip(t / T, 0.0, 1.0)
        ramp = (t >= 0.0) & (t < T)  # breakpoints take the right limit
        after = t >= T
        # evaluate the power series at min(x, 1 - x) (small argument, no cancellation) via
        # S(x) = 1 - S(1-x), S^(j)(x) = (-1)^(j+1) S^(j)(1-x) (j >= 1) and
        # Sint(x) = x - 1/2 + Sint(1-x)
        hi = x > 0.5
        y = np.where(hi, 1.0 - x, x)
        s = np.zeros((order + 1, t.size))
        # inside the ramp: s = w T Sint(x), s^(j) = w T^(1-j) S^(j-1)(x)
        sint = P.polyval(y, self._Sint)
        sint = np.where(hi, x - 0.5 + sint, sint)
        s[0] = np.where(ramp, w * T * sint, 0.0)
        for j in range(1, order + 1):
            dS = P.polyder(self._S, j - 1) if j - 1 > 0 else self._S
            val = P.polyval(y, dS)
            if j == 1:
                val = np.where(hi, 1.0 - val, val)
            elif j % 2 == 1:  # S^(j-1) with j-1 even >= 2: odd reflection
                val = np.where(hi, -val, val)
            s[j] = np.where(ramp, w * T ** (1 - j) * val, 0.0)
        # after the ramp: integral_0^T S(t/T) dt = T/2 by the symmetry S(x) + S(1-x) = 1
        s[0] = np.where(after, w * (t - 0.5 * T), s[0])
        if order >= 1:
            s[1] = np.where(after, w, s[1])
        s[0] += self.phase
        return s

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        g = exp_i_derivatives(self.path_angle(t, order))
        out = _circle_out(t.size, order, self.center, self.yaw)
        out[:, :, 0] = (self.radius * g.real).T
        out[:, :, 1] = (self.radius * g.imag).T
        out[:, 0, 0] += self.center[0]
        out[:, 0, 1] += self.center[1]
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "ramped_circle"``)."""
        return {"kind": self.kind, "radius": self.radius, "v_max": self.v_max,
                "accel": self.accel, "center": list(self.center), "yaw": self.yaw,
                "smooth_order": self.smooth_order, "phase": self.phase}


# --------------------------------------------------------------------------------------
# Lemniscate, Helix
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Lemniscate(_Base):
    """Lemniscate of Gerono (figure-eight) at constant altitude and yaw::

        X = cx + a sin(omega t),  Y = cy + a sin(omega t) cos(omega t) = cy + (a/2) sin(2 omega t)

    (Gerono, not Bernoulli: it is a trigonometric polynomial, so every derivative is exact
    and cheap.)  Half-width ``a`` along X, ``a/2`` along Y; speed at the crossing
    ``a |omega| sqrt(2)``.

    Parameters
    ----------
    a : float
        Half-width in m, > 0.
    omega : float
        rad/s (one figure-eight takes 2 pi / |omega|).
    center : tuple of 3 float, optional
        (cx, cy, cz) in m (default (0, 0, 1)).
    yaw : float, optional
        Constant psi in rad (default 0).

    Notes
    -----
    C^infinity; ``duration`` is one period 2 pi / |omega| (None if omega = 0).
    """

    a: float
    omega: float
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw: float = 0.0

    kind: ClassVar[str] = "lemniscate"
    smoothness: ClassVar[int] = C_INFINITY

    def __post_init__(self) -> None:
        n = "Lemniscate"
        object.__setattr__(self, "a", _float(n, "a", self.a, positive=True))
        object.__setattr__(self, "omega", _float(n, "omega", self.omega))
        object.__setattr__(self, "center", _vec3(n, "center", self.center))
        object.__setattr__(self, "yaw", _float(n, "yaw", self.yaw))

    @property
    def duration(self) -> float | None:
        """One period 2 pi / |omega| (s), None if omega = 0."""
        return 2.0 * math.pi / abs(self.omega) if self.omega != 0.0 else None

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        w = self.omega
        s1, _ = _sin_cos_derivatives(w * t, w, order)
        s2, _ = _sin_cos_derivatives(2.0 * w * t, 2.0 * w, order)
        out = _circle_out(t.size, order, self.center, self.yaw)
        out[:, :, 0] = (self.a * s1).T
        out[:, :, 1] = (0.5 * self.a * s2).T
        out[:, 0, 0] += self.center[0]
        out[:, 0, 1] += self.center[1]
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "lemniscate"``)."""
        return {"kind": self.kind, "a": self.a, "omega": self.omega,
                "center": list(self.center), "yaw": self.yaw}


@dataclass(frozen=True)
class Helix(_Base):
    """Helix: a circle in X-Y with constant climb rate::

        X = cx + R cos(omega t + phase),  Y = cy + R sin(omega t + phase),  Z = cz + climb_rate t

    Parameters
    ----------
    radius : float
        R in m, > 0.
    omega : float
        rad/s.
    climb_rate : float
        dZ/dt in m/s (negative descends).
    center : tuple of 3 float, optional
        (cx, cy, cz) in m, the position of the axis at t = 0 (default (0, 0, 1)).
    phase : float, optional
        rad (default 0).
    yaw : float, optional
        Constant psi in rad (default 0).

    Notes
    -----
    C^infinity; ``duration`` is one turn 2 pi / |omega| (None if omega = 0).
    """

    radius: float
    omega: float
    climb_rate: float
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    phase: float = 0.0
    yaw: float = 0.0

    kind: ClassVar[str] = "helix"
    smoothness: ClassVar[int] = C_INFINITY

    def __post_init__(self) -> None:
        n = "Helix"
        object.__setattr__(self, "radius", _float(n, "radius", self.radius, positive=True))
        object.__setattr__(self, "omega", _float(n, "omega", self.omega))
        object.__setattr__(self, "climb_rate", _float(n, "climb_rate", self.climb_rate))
        object.__setattr__(self, "center", _vec3(n, "center", self.center))
        object.__setattr__(self, "phase", _float(n, "phase", self.phase))
        object.__setattr__(self, "yaw", _float(n, "yaw", self.yaw))

    @property
    def duration(self) -> float | None:
        """One turn 2 pi / |omega| (s), None if omega = 0."""
        return 2.0 * math.pi / abs(self.omega) if self.omega != 0.0 else None

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        ds, dc = _sin_cos_derivatives(self.omega * t + self.phase, self.omega, order)
        out = _circle_out(t.size, order, self.center, self.yaw)
        out[:, :, 0] = (self.radius * dc).T
        out[:, :, 1] = (self.radius * ds).T
        out[:, 0, 0] += self.center[0]
        out[:, 0, 1] += self.center[1]
        out[:, 0, 2] += self.climb_rate * t
        if order >= 1:
            out[:, 1, 2] = self.climb_rate
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "helix"``)."""
        return {"kind": self.kind, "radius": self.radius, "omega": self.omega,
                "climb_rate": self.climb_rate, "center": list(self.center),
                "phase": self.phase, "yaw": self.yaw}


# --------------------------------------------------------------------------------------
# MinimumSnap
# --------------------------------------------------------------------------------------


def _falling(j: np.ndarray, k: int) -> np.ndarray:
    """j (j-1) ... (j-k+1) elementwise (0 where j < k)."""
    out = np.ones_like(j, dtype=float)
    for i in range(k):
        out = out * (j - i)
    return np.where(j >= k, out, 0.0)


@dataclass(frozen=True)
class MinimumSnap(_Base):
    """Minimum-snap piecewise polynomial through waypoints, held constant outside.

    On segment i, ``t in [t_i, t_{i+1}]``, ``h_i = t_{i+1} - t_i``, ``tau = (t - t_i)/h_i``,
    each coordinate is ``p_i(tau) = sum_{j=0..11} c_ij tau^j`` (degree 11).  The
    coefficients minimize ``sum_i integral ||d^4 p_i / dt^4||^2 dt`` subject to

    * ``p_i(t_i) = w_i``, ``p_i(t_{i+1}) = w_{i+1}`` (passes through every waypoint),
    * derivatives 1..6 continuous at interior waypoints,
    * derivatives 1..5 equal to zero at ``t_0`` and ``t_{n-1}`` (start and stop at rest).

    This equality-constrained QP is solved through its KKT system.  Before ``t_0`` the
    reference holds ``w_0`` and after ``t_{n-1}`` it holds ``w_{n-1}`` (all derivatives
    zero); because derivatives 1..5 vanish at the ends, that transition is C^5.

    Parameters
    ----------
    waypoints : array-like, shape (n, 3)
        (X, Y, Z) in m, n >= 2, finite.
    times : array-like, shape (n,)
        Arrival times in s, finite, strictly increasing.
    yaw : float, optional
        Constant psi in rad (default 0).

    Notes
    -----
    ``smoothness == 5``: C^6 on the open interval (t_0, t_{n-1}) including the interior
    waypoints, C^5 at t_0 and t_{n-1} where the 6th derivative jumps to the hold.
    (Zero end derivatives only up to the 4th, as a degree-9 design would give, would
    make the hold transition merely C^4.)  ``duration`` is ``t_{n-1}``.

    The QP conditioning grows like (longest / shortest segment duration)^7; ratios up to
    about 50 are solved with waypoint errors below 1e-8 m.  Beyond that the constructor
    raises TrajectoryError (split long segments with extra waypoints).
    """

    waypoints: Any
    times: Any
    yaw: float = 0.0

    kind: ClassVar[str] = "minimum_snap"
    smoothness: ClassVar[int] = 5
    degree: ClassVar[int] = 11
    end_order: ClassVar[int] = 5  # derivatives 1..end_order vanish at the ends
    continuity: ClassVar[int] = 6  # derivatives 1..continuity continuous at interior points

    _coef: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = "MinimumSnap"
        try:
            W = np.array(self.waypoints, dtype=float)
        except (TypeError, ValueError):
            raise TrajectoryError(
                f"{n}.waypoints = {self.waypoints!r} is not numeric; give an (n, 3) array in m"
            ) from None
        if W.ndim != 2 or W.shape[1] != 3:
            raise TrajectoryError(
                f"{n}.waypoints has shape {W.shape}; it must be (n, 3) rows of (X, Y, Z) in m"
            )
        if W.shape[0] < 2:
            raise TrajectoryError(
                f"{n}.waypoints has {W.shape[0]} row(s); at least 2 waypoints are needed"
            )
        if not np.all(np.isfinite(W)):
            r = int(np.argwhere(~np.isfinite(W))[0, 0])
            raise TrajectoryError(
                f"{n}.waypoints[{r}] = {W[r].tolist()} is not finite; every waypoint must be finite"
            )
        try:
            T = np.array(self.times, dtype=float)
        except (TypeError, ValueError):
            raise TrajectoryError(
                f"{n}.times = {self.times!r} is not numeric; give n increasing times in s"
            ) from None
        if T.shape != (W.shape[0],):
            raise TrajectoryError(
                f"{n}.times has shape {T.shape}; it must be ({W.shape[0]},), one time per waypoint"
            )
        if not np.all(np.isfinite(T)):
            r = int(np.argwhere(~np.isfinite(T))[0, 0])
            raise TrajectoryError(
                f"{n}.times[{r}] = {float(T[r])!r} is not finite; times must be finite"
            )
        dT = np.diff(T)
        if np.any(dT <= 0):
            r = int(np.argwhere(dT <= 0)[0, 0]) + 1
            raise TrajectoryError(
                f"{n}.times[{r}] = {float(T[r])!r} is not greater than times[{r - 1}] = "
                f"{float(T[r - 1])!r}; "
                "times must be strictly increasing"
            )
        object.__setattr__(self, "waypoints", tuple(tuple(float(v) for v in row) for row in W))
        object.__setattr__(self, "times", tuple(float(v) for v in T))
        object.__setattr__(self, "yaw", _float(n, "yaw", self.yaw))
        object.__setattr__(self, "_coef", self._solve(W, T))

    # -- QP ----------------------------------------------------------------------------

    @classmethod
    def _snap_gram(cls) -> np.ndarray:
        """Q[j, l] = integral_0^1 (d^4 tau^j)(d^4 tau^l) dtau on the unit interval."""
        j = np.arange(cls.degree + 1)
        a = _falling(j, 4)
        denom = j[:, None] + j[None, :] - 7
        with np.errstate(divide="ignore", invalid="ignore"):
            Q = np.where((j[:, None] >= 4) & (j[None, :] >= 4), np.outer(a, a) / denom, 0.0)
        return Q

    @classmethod
    def _snap_basis(cls) -> np.ndarray:
        """(12, 12) change of basis for the QP.

        Column j < 4 is tau^j; column 4 + l is the 4-fold integral from 0 of
        sqrt(2l+1) P_l(2 tau - 1) (orthonormal shifted Legendre), so the snap Gram matrix
        of the columns on [0, 1] is diag(0, 0, 0, 0, 1, ..., 1).
        """
        P = np.polynomial.polynomial
        nc = cls.degree + 1
        Tb = np.zeros((nc, nc))
        Tb[:4, :4] = np.eye(4)
        for ell in range(nc - 4):
            c_s = np.polynomial.legendre.leg2poly(np.eye(ell + 1)[ell])
            poly = np.zeros(1)
            for j, cj in enumerate(c_s):
                poly = P.polyadd(poly, cj * P.polypow([-1.0, 2.0], j))
            q = P.polyint(poly * math.sqrt(2 * ell + 1), 4)
            Tb[: q.size, 4 + ell] = q
        return Tb

    @classmethod
    def _row(cls, k: int, tau: float) -> np.ndarray:
        """d^k/dtau^k of [1, tau, ..., tau^deg] at tau."""
        j = np.arange(cls.degree + 1)
        p = np.where(j >= k, j - k, 0)
        return _falling(j, k) * np.where(j >= k, float(tau) ** p, 0.0)

    def _solve(self, W: np.ndarray, T: np.ndarray) -> np.ndarray:
        m = W.shape[0] - 1
        nc = self.degree + 1
        h = np.diff(T)
        N = m * nc
        rows: list[np.ndarray] = []
        rhs: list[np.ndarray] = []

        def add(entries: list[tuple[int, np.ndarray]], b: np.ndarray) -> None:
            r = np.zeros(N)
            for seg, vec in entries:
                r[seg * nc:(seg + 1) * nc] += vec
            rows.append(r)
            rhs.append(b)

        zero = np.zeros(3)
        add([(0, self._row(0, 0.0))], W[0])
        for k in range(1, self.end_order + 1):
            add([(0, self._row(k, 0.0))], zero)
        for i in range(1, m):
            add([(i - 1, self._row(0, 1.0))], W[i])
            add([(i, self._row(0, 0.0))], W[i])
            hb = 0.5 * (h[i - 1] + h[i])
            for k in range(1, self.continuity + 1):
                # (hb/h_{i-1})^k p_{i-1}^(k)(1) - (hb/h_i)^k p_i^(k)(0) = 0  (scaled d^k/dt^k)
                add([(i - 1, (hb / h[i - 1]) ** k * self._row(k, 1.0)),
                     (i, -((hb / h[i]) ** k) * self._row(k, 0.0))], zero)
        add([(m - 1, self._row(0, 1.0))], W[m])
        for k in range(1, self.end_order + 1):
            add([(m - 1, self._row(k, 1.0))], zero)
        A = np.array(rows)
        b = np.array(rhs)
        # KKT conditions of min sum_i h_i^-7 ||snap_i||^2 s.t. A x = b, solved by the
        # null-space method in a basis where the snap cost is a plain sum of squares:
        # c_i = Tb y_i with y_i[:4] the cubic part (no snap) and ||snap_i||^2 = ||y_i[4:]||^2
        # (4-fold integrals of orthonormal shifted Legendre polynomials).  Then y = y_p + Z u
        # with Ay Z = 0 and u = argmin ||Wh (y_p + Z u)[snap part]|| by least squares, never
        # forming the squared (ratio^7-conditioned) reduced Hessian.
        Tb = self._snap_basis()
        Ay = A @ sla.block_diag(*([Tb] * m))
        ncon = Ay.shape[0]
        rn = np.linalg.norm(Ay, axis=1)
        Ay, b = Ay / rn[:, None], b / rn[:, None]
        y_p = np.linalg.lstsq(Ay, b, rcond=None)[0]
        Z = sla.null_space(Ay)
        if Z.shape[1]:
            sel = np.concatenate([i * nc + np.arange(4, nc) for i in range(m)])
            wh = np.repeat((h.min() / h) ** 3.5, nc - 4)[:, None]  # sqrt of h_i^-7 (scaled)
            u = np.linalg.lstsq(wh * Z[sel], -(wh * y_p[sel]), rcond=None)[0]
            y = y_p + Z @ u
        else:
            y = y_p
        resid = np.max(np.abs(Ay @ y - b)) if ncon else 0.0
        tol = 1e-9 * max(1.0, float(np.max(np.abs(W))))
        x = np.einsum("jl,mla->mja", Tb, y.reshape(m, nc, 3))
        if not np.all(np.isfinite(x)) or resid > tol:
            raise TrajectoryError(
                f"MinimumSnap: the KKT solve is inaccurate (constraint residual {resid:.3g} m); "
                f"segment durations range from {h.min():.3g} s to {h.max():.3g} s, "
                "respace the times or split long segments with extra waypoints"
            )
        return x


    # -- public ------------------------------------------------------------------------

    @property
    def coefficients(self) -> np.ndarray:
        """Segment coefficients, shape (n - 1, 12, 3): ascending powers of tau = (t - t_i)/h_i.

        A copy; ``coefficients[i, j, a]`` multiplies tau^j for coordinate a (X, Y, Z) in m.
        """
        return self._coef.copy()

    @property
    def duration(self) -> float:
        """Last waypoint time (s)."""
        return self.times[-1]

    def snap_cost(self) -> float:
        """Integral over [t_0, t_{n-1}] of the squared snap norm, sum over X, Y, Z (m^2/s^7)."""
        Q1 = self._snap_gram()
        h = np.diff(np.asarray(self.times))
        return float(sum(h[i] ** -7 * np.einsum("ja,jk,ka->", c, Q1, c)
                         for i, c in enumerate(self._coef)))

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        T = np.asarray(self.times)
        W = np.asarray(self.waypoints)
        m = T.size - 1
        seg = np.clip(np.searchsorted(T, t, side="right") - 1, 0, m - 1)
        h = T[seg + 1] - T[seg]
        tau = (t - T[seg]) / h
        before = t < T[0]
        after = t >= T[-1]
        inside = ~(before | after)
        out = np.zeros((t.size, order + 1, 4))
        C = self._coef[seg]  # (N, 12, 3)
        j = np.arange(self.degree + 1)
        for k in range(min(order, self.degree) + 1):
            Ck = C[:, k:, :] * _falling(j[k:], k)[None, :, None]
            val = np.zeros((t.size, 3))
            for col in range(Ck.shape[1] - 1, -1, -1):  # Horner in tau
                val = val * tau[:, None] + Ck[:, col, :]
            out[:, k, :3] = np.where(inside[:, None], val / h[:, None] ** k, 0.0)
        out[:, 0, :3] = np.where(before[:, None], W[0], out[:, 0, :3])
        out[:, 0, :3] = np.where(after[:, None], W[-1], out[:, 0, :3])
        out[:, 0, 3] = self.yaw
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "minimum_snap"``)."""
        return {"kind": self.kind, "waypoints": [list(w) for w in self.waypoints],
                "times": list(self.times), "yaw": self.yaw}


# --------------------------------------------------------------------------------------
# CsvReference
# --------------------------------------------------------------------------------------

_CSV_DEGREE: Final[int] = 7
_CSV_PENALTY_ORDER: Final[int] = 4
_CSV_MAX_INTERVALS: Final[int] = 200
_CSV_GCV_GRID: Final[int] = 60
_CSV_NAMES: Final[dict[str, int]] = {"t": 0, "time": 0, "x": 1, "y": 2, "z": 3, "psi": 4, "yaw": 4}
_CSV_COLS: Final[tuple[str, ...]] = ("t", "X", "Y", "Z", "psi")


def _load_csv(path: str) -> np.ndarray:
    """Parse a t, X, Y, Z[, psi] CSV file into an (n, 5) array (psi = 0 if absent)."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise TrajectoryError(f"CsvReference.source = {path!r} cannot be read: {exc.strerror}") from None
    cols: list[int] | None = None
    names: list[str] = []
    rows: list[list[float]] = []
    linenos: list[int] = []
    for ln, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        toks = [tok.strip() for tok in line.split(",")]
        if cols is None:
            try:
                [float(tok) for tok in toks]
                is_header = False
            except ValueError:
                is_header = True
            if is_header:
                low = [tok.lower() for tok in toks]
                bad = [tok for tok in low if tok not in _CSV_NAMES]
                if bad:
                    raise TrajectoryError(
                        f"{path}: line {ln}: header field {bad[0]!r} is unknown; "
                        "columns must be named t, X, Y, Z and optionally psi"
                    )
                idx = [_CSV_NAMES[tok] for tok in low]
                if sorted(idx) not in ([0, 1, 2, 3], [0, 1, 2, 3, 4]):
                    raise TrajectoryError(
                        f"{path}: line {ln}: header {line!r} must name each of t, X, Y, Z once "
                        "(and optionally psi)"
                    )
                cols, names = idx, [_CSV_COLS[i] for i in idx]
                continue
            if len(toks) not in (4, 5):
                raise TrajectoryError(
                    f"{path}: line {ln}: {len(toks)} fields; expected 4 (t, X, Y, Z) or 5 "
                    "(t, X, Y, Z, psi)"
                )
            cols = list(range(len(toks)))
            names = list(_CSV_COLS[: len(toks)])
        if len(toks) != len(cols):
            raise TrajectoryError(
                f"{path}: line {ln}: {len(toks)} fields; expected {len(cols)} ({', '.join(names)})"
            )
        row = [0.0] * 5
        for tok, c, name in zip(toks, cols, names):
            try:
                v = float(tok)
            except ValueError:
                raise TrajectoryError(
                    f"{path}: line {ln}: field {name} = {tok!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise TrajectoryError(
                    f"{path}: line {ln}: field {name} = {tok!r} is not finite; "
                    "every value must be a finite number"
                )
            row[c] = v
        rows.append(row)
        linenos.append(ln)
    data = np.array(rows, dtype=float).reshape(-1, 5)
    _check_rows(data, [f"line {ln}" for ln in linenos], f"{path}")
    return data


def _check_rows(data: np.ndarray, labels: list[str], what: str) -> None:
    """Row count and strictly increasing t; ``labels[r]`` names row r ("line 7", "row 3")."""
    n = data.shape[0]
    if n < _CSV_DEGREE + 1:
        raise TrajectoryError(
            f"{what} has {n} data rows; at least {_CSV_DEGREE + 1} are needed for the "
            f"degree-{_CSV_DEGREE} spline"
        )
    dt = np.diff(data[:, 0])
    if np.any(dt <= 0):
        r = int(np.argwhere(dt <= 0)[0, 0]) + 1
        raise TrajectoryError(
            f"{what}: {labels[r]}: t = {float(data[r, 0])!r} is not greater than the previous "
            f"t = {float(data[r - 1, 0])!r} ({labels[r - 1]}); times must be strictly increasing"
        )


def _array_data(src: Any) -> np.ndarray:
    try:
        a = np.array(src, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(
            "CsvReference.source is neither a path nor a numeric (n, 4|5) array"
        ) from None
    if a.ndim != 2 or a.shape[1] not in (4, 5):
        raise TrajectoryError(
            f"CsvReference.source has shape {a.shape}; an array must be (n, 4) with columns "
            "t, X, Y, Z or (n, 5) with t, X, Y, Z, psi"
        )
    if not np.all(np.isfinite(a)):
        r, c = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
        raise TrajectoryError(
            f"CsvReference.source: row {r}: field {_CSV_COLS[c]} = {float(a[r, c])!r} is not finite; "
            "every value must be finite"
        )
    out = np.zeros((a.shape[0], 5))
    out[:, : a.shape[1]] = a
    _check_rows(out, [f"row {r}" for r in range(a.shape[0])], "CsvReference.source")
    return out


def _pspline_fit(t: np.ndarray, Y: np.ndarray, taus: list[float | None]) -> tuple[BSpline, list[float]]:
    """Penalized degree-7 B-spline fit of each column of Y (exact derivative penalty).

    Minimizes ``sum_i (y_i - f(t_i))^2 + lam integral (f^(4))^2 dt`` with
    ``lam = tau^8 / dt_mean``, i.e. a low-pass of corner angular frequency ~ 1/tau.  Columns
    whose tau is None get the generalized cross-validation (GCV) choice over a log grid.

    Numerics: the normal equations are never formed (their rounding leaks into the
    penalty's null space, the cubics).  With ``[B | Y] = Q [[R, z], [0, r]]`` and the
    penalty factor ``L`` (``c^T P c = ||L c||^2``), the SVD ``L R^-1 = U diag(sig) V^T``
    (Demmler-Reinsch basis) makes every lam cost O(ncoef): ``c = R^-1 V diag(1/(1 + lam
    sig^2)) V^T z``, ``trace(H) = sum 1/(1 + lam sig^2)``.  If B is rank deficient (data
    gaps), each lam is solved by a QR factorization of the stacked problem instead.
    """
    k, q = _CSV_DEGREE, _CSV_PENALTY_ORDER
    n, ncol = t.size, Y.shape[1]
    a, b = float(t[0]), float(t[-1])
    m = int(max(1, min(_CSV_MAX_INTERVALS, (n - k) // 2)))
    h = (b - a) / m
    ku = np.arange(-k, m + k + 1, dtype=float)  # knots in units of h
    kn = a + h * ku
    kn[k], kn[k + m] = a, b
    nc = kn.size - k - 1
    # exact penalty factor in knot units: integral (g^(q))^2 du by Gauss-Legendre
    xg, wg = np.polynomial.legendre.leggauss(k - q + 1)
    pts = (np.arange(m)[:, None] + 0.5 * (xg[None, :] + 1.0)).ravel()
    wts = np.tile(0.5 * wg, m)
    D = BSpline(ku, np.eye(nc), k).derivative(q)(pts)
    L = np.linalg.qr(np.sqrt(wts)[:, None] * D, mode="r")
    # R factor of [B | Y], accumulated over row chunks
    Rf = np.zeros((0, nc + ncol))
    chunk = 4096
    for s0 in range(0, n, chunk):
        Bc = BSpline.design_matrix(t[s0:s0 + chunk], kn, k).toarray()
        Rf = np.linalg.qr(np.vstack([Rf, np.hstack([Bc, Y[s0:s0 + chunk]])]), mode="r")
    Rf = np.vstack([Rf, np.zeros((max(0, nc + ncol - Rf.shape[0]), nc + ncol))])
    R, z = Rf[:nc, :nc], Rf[:nc, nc:]
    rss0 = (Rf[nc:, nc:] ** 2).sum(0)
    dt = (b - a) / (n - 1)
    d = np.abs(np.diag(R))
    full_rank = bool(d.min() > 1e-10 * d.max())
    if full_rank:
        Mt = sla.solve_triangular(R, L.T, trans="T")  # (L R^-1)^T
        _, sv, Vt = np.linalg.svd(Mt.T)  # Vt is (nc, nc); L may have fewer rows than nc
        sig = np.zeros(nc)
        sig[: sv.size] = sv
        zv = Vt @ z  # (nc, ncol)

    def solve(tau: float) -> tuple[np.ndarray, np.ndarray, float]:
        lam = tau ** (2 * q) / dt * h ** (1 - 2 * q)
        if full_rank:
            f = 1.0 / (1.0 + lam * sig**2)
            C = sla.solve_triangular(R, Vt.T @ (f[:, None] * zv))
            rss = rss0 + (((1.0 - f)[:, None] * zv) ** 2).sum(0)
            return C, rss, float(f.sum())
        # rank-deficient B: R factor of [[R, z], [sqrt(lam) L, 0]] (data + penalty have full
        # rank), trace(H) = ||R Ra^-1||_F^2
        aug = np.vstack([np.hstack([R, z]), np.hstack([math.sqrt(lam) * L,
                                                       np.zeros((L.shape[0], ncol))])])
        Ra = np.linalg.qr(aug, mode="r")[:nc]
        C = sla.solve_triangular(Ra[:, :nc], Ra[:, nc:])
        rss = rss0 + ((R @ C - z) ** 2).sum(0)
        G = sla.solve_triangular(Ra[:, :nc], R.T, trans="T")
        return C, rss, float((G**2).sum())

    coefs = np.zeros((nc, ncol))
    chosen: list[float] = [0.0] * ncol
    auto = [j for j, tau in enumerate(taus) if tau is None]
    if auto:
        best = np.full(ncol, np.inf)
        for tau in np.geomspace(dt, 0.5 * (b - a), _CSV_GCV_GRID):
            C, rss, trH = solve(float(tau))
            if n - trH <= 1e-6 * n:
                continue
            gcv = n * rss / (n - trH) ** 2
            for j in auto:
                if gcv[j] < best[j]:
                    best[j] = gcv[j]
                    coefs[:, j] = C[:, j]
                    chosen[j] = float(tau)
        for j in auto:
            if not np.isfinite(best[j]):  # pragma: no cover - degenerate tiny data sets
                C, _, _ = solve(float(dt))
                coefs[:, j], chosen[j] = C[:, j], float(dt)
    for j, tau in enumerate(taus):
        if tau is not None:
            C, _, _ = solve(float(tau))
            coefs[:, j], chosen[j] = C[:, j], float(tau)
    return BSpline(kn, coefs, k), chosen


@dataclass(frozen=True, eq=False)
class CsvReference(_Base):
    """Reference sampled in a file or array, smoothed by a degree-7 B-spline (C^6).

    Columns are ``t, X, Y, Z[, psi]`` (s, m, m, m, rad); psi defaults to 0 and is
    unwrapped (``np.unwrap``) before fitting.  A CSV file may start with a header naming
    the columns (``t``/``time``, ``X``, ``Y``, ``Z``, ``psi``/``yaw``, any order, case
    insensitive); ``#`` starts a comment; fields are comma separated.

    Each coordinate f is the degree-7 B-spline on uniform knots (min(200, (n-7)//2)
    intervals) minimizing ``sum_i (y_i - f(t_i))^2 + lam integral (f^(4))^2 dt``,
    ``lam = tau^8 / dt_mean``: a low-pass whose response to angular frequency w is about
    ``1 / (1 + (w tau)^8)``.  Derivatives are those of the spline (``BSpline.derivative``).

    Parameters
    ----------
    source : str, os.PathLike or array-like, shape (n, 4) or (n, 5)
        CSV path or data array; n >= 8 rows, strictly increasing t, finite values.
    smoothing : float or None, optional
        ``None`` (default): tau chosen per coordinate by generalized cross-validation.
        ``0``: interpolating degree-7 spline (not-a-knot), for exact data.
        ``> 0``: smoothing time scale tau in s (content faster than ~1/tau rad/s removed).
    outside : {"hold", "extrapolate"}, optional
        Outside [t_0, t_{n-1}]: ``"hold"`` (default) holds the end value with zero
        derivatives; ``"extrapolate"`` continues the end polynomial pieces.

    Attributes
    ----------
    data : ndarray, shape (n, 5)
        The parsed samples (t, X, Y, Z, psi unwrapped), read-only.
    fitted_smoothing : tuple of 4 float
        tau (s) used for X, Y, Z, psi (0 for interpolation).

    Notes
    -----
    ``smoothness == 6``: C^6 on [t_0, t_{n-1}] (and everywhere with ``"extrapolate"``).
    With ``"hold"`` the derivatives jump at the ends unless the data start and stop at
    rest.  With penalized smoothing the spline obeys natural end conditions, so
    derivatives of order >= 4 are biased toward 0 within a few tau of the ends.
    ``duration`` is ``t_{n-1}``.
    """

    source: Any
    smoothing: float | None = None
    outside: str = "hold"

    kind: ClassVar[str] = "csv"
    smoothness: ClassVar[int] = 6

    data: np.ndarray = field(init=False, repr=False)
    fitted_smoothing: tuple[float, float, float, float] = field(init=False)
    path: str | None = field(init=False, repr=False)
    _splines: tuple[BSpline, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        src = self.source
        if isinstance(src, (str, os.PathLike)):
            path: str | None = os.fspath(src)
            data = _load_csv(path)
        else:
            path = None
            data = _array_data(src)
        sm = self.smoothing
        if sm is not None:
            sm = _float("CsvReference", "smoothing", sm)
            if sm < 0:
                raise TrajectoryError(
                    f"CsvReference.smoothing = {sm!r} must be None (automatic), 0 "
                    "(interpolate) or a time scale > 0 in s"
                )
        if self.outside not in ("hold", "extrapolate"):
            raise TrajectoryError(
                f"CsvReference.outside = {self.outside!r} must be 'hold' or 'extrapolate'"
            )
        data[:, 4] = np.unwrap(data[:, 4])
        data.setflags(write=False)
        t = data[:, 0]
        if sm == 0.0:
            spl = make_interp_spline(t, data[:, 1:], k=_CSV_DEGREE)
            chosen = [0.0] * 4
        else:
            spl, chosen = _pspline_fit(t, data[:, 1:], [sm] * 4)
        spl.extrapolate = True
        splines = tuple(spl.derivative(k) if k else spl for k in range(_CSV_DEGREE + 1))
        object.__setattr__(self, "smoothing", sm)
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "fitted_smoothing", tuple(chosen))
        object.__setattr__(self, "_splines", splines)

    @property
    def duration(self) -> float:
        """Last sample time (s)."""
        return float(self.data[-1, 0])

    def _evaluate(self, t: np.ndarray, order: int) -> np.ndarray:
        t0, t1 = float(self.data[0, 0]), float(self.data[-1, 0])
        hold = self.outside == "hold"
        tc = np.clip(t, t0, t1) if hold else t
        out = np.zeros((t.size, order + 1, 4))
        for k in range(min(order, _CSV_DEGREE) + 1):
            val = self._splines[k](tc)
            if hold and k > 0:
                # right limit at the breakpoints t0, t1
                val = np.where(((t >= t0) & (t < t1))[:, None], val, 0.0)
            out[:, k, :] = val
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (``kind = "csv"``): the path, or the data rows inline."""
        d: dict[str, Any] = {"kind": self.kind, "outside": self.outside}
        if self.path is not None:
            d["path"] = self.path
        else:
            d["data"] = self.data.tolist()
        if self.smoothing is not None:
            d["smoothing"] = self.smoothing
        return d


# --------------------------------------------------------------------------------------
# reference_from_dict
# --------------------------------------------------------------------------------------

_KINDS: Final[dict[str, type]] = {
    c.kind: c for c in (Hover, Circle, RampedCircle, Lemniscate, Helix, MinimumSnap, CsvReference)
}


def reference_from_dict(d: dict[str, Any]) -> Reference:
    """Rebuild a reference from the output of its ``to_dict()``.

    Parameters
    ----------
    d : dict
        Must contain ``"kind"`` (one of hover, circle, ramped_circle, lemniscate, helix,
        minimum_snap, csv) and that class's parameters; missing ones take their defaults.

    Returns
    -------
    Reference

    Raises
    ------
    TrajectoryError
        Unknown kind, unknown key or invalid value (the message names the field).
    """
    if not isinstance(d, dict):
        raise TrajectoryError(f"reference description {d!r} must be a dict with a 'kind' key")
    if "kind" not in d:
        raise TrajectoryError(
            f"reference description has no 'kind' key; use one of {sorted(_KINDS)}"
        )
    kind = d["kind"]
    if kind not in _KINDS:
        raise TrajectoryError(f"kind = {kind!r} is unknown; use one of {sorted(_KINDS)}")
    cls = _KINDS[kind]
    kw = {key: val for key, val in d.items() if key != "kind"}
    if cls is CsvReference:
        if ("path" in kw) == ("data" in kw):
            raise TrajectoryError("a 'csv' reference needs exactly one of 'path' or 'data'")
        kw["source"] = kw.pop("path") if "path" in kw else kw.pop("data")
    allowed = {f for f, spec in cls.__dataclass_fields__.items() if spec.init}
    for key in kw:
        if key not in allowed:
            raise TrajectoryError(
                f"{kind}: key {key!r} is unknown; allowed keys are {sorted(allowed)}"
            )
    for key in ("center", "position"):
        if key in kw and isinstance(kw[key], list):
            kw[key] = tuple(kw[key])
    try:
        return cls(**kw)
    except TypeError as exc:
        raise TrajectoryError(f"{kind}: {exc}") from None
