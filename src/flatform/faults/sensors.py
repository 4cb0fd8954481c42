"""Sensor faults of each agent's own measurement: bias, outliers, quantization, a slower rate.

y(k) = Q(x(k) + n(k) + b + o(k)) at the measurement steps (k a multiple of
``measurement_every``), held in between (sample and hold); n is the Gaussian ``sensors``
noise (unchanged stream), b a constant bias (``bias`` + a draw N(0, ``bias_std``^2) per agent
and component, once), o an outlier: +-``outlier_magnitude`` (random sign) with probability
``outlier_probability`` per sample and component; Q rounds to the quantization step
(q round(y / q)). Draws from ``faults.seed``, period by period (chunk-independent).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SensorDraws", "quantize", "group12"]


def group12(v) -> np.ndarray:
    """Four per-group values (position, velocity, angle, rate) as 12 per-component values.

    Parameters
    ----------
    v : sequence of 4 floats

    Returns
    -------
    ndarray, shape (12,)
    """
    return np.repeat(np.asarray(v, dtype=float), 3)


def quantize(y: np.ndarray, q: np.ndarray) -> np.ndarray:
    """q round(y / q) where q > 0, y elsewhere (numpy's round half to even, as the kernel's).

    Parameters
    ----------
    y : ndarray, shape (..., 12)
    q : ndarray, shape (..., 12)
        Steps (0: none).

    Returns
    -------
    ndarray, shape like y
    """
    safe = np.where(q > 0, q, 1.0)
    return np.where(q > 0, np.round(y / safe) * safe, y)


class SensorDraws:
    """The sensor faults of one run's n agents.

    Parameters
    ----------
    s : SensorFaultsModel
        ``faults.sensors``.
    n : int
        Agents.
    seed : int
        ``faults.seed``.
    """

    def __init__(self, s: Any, n: int, seed: int) -> None:
        ss = np.random.SeedSequence([int(seed), 14, 2])
        g_bias, self._g_out, self._g_sign = (np.random.default_rng(c) for c in ss.spawn(3))
        self.n = n
        self.bias = group12(s.bias)[None] + g_bias.standard_normal((n, 12)) * group12(s.bias_std)[None]  # (n, 12)
        self.p_out = float(s.outlier_probability)
        self.mag = group12(s.outlier_magnitude)
        self.q = group12(s.quantization)
        self.every = int(s.measurement_every)
        self.additive = bool(np.any(self.bias != 0) or (self.p_out > 0 and np.any(self.mag > 0)))

    def chunk(self, m: int) -> np.ndarray:
        """The additive faults (bias + outliers) of the next m control steps (advances the streams).

        Parameters
        ----------
        m : int
            Steps.

        Returns
        -------
        ndarray, shape (m, n, 12)
            m, m/s, rad, rad/s.
        """
        out = np.broadcast_to(self.bias, (m, self.n, 12)).copy()
        if self.p_out > 0:
            hit = self._g_out.random((m, self.n, 12)) < self.p_out
            sign = np.where(self._g_sign.random((m, self.n, 12)) < 0.5, -1.0, 1.0)
            out += np.where(hit, sign * self.mag, 0.0)
        return out
