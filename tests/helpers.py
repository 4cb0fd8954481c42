"""Shared test helpers (independent reference routes, written once)."""

from __future__ import annotations

import numpy as np

from flatform import quadrotor_dynamics


def numpy_rk4(x, u, params, dt, n):
    """n classic RK4 steps of eq. (3) with u held, from the public numpy dynamics."""
    xn = np.array(x, dtype=float)
    for _ in range(n):
        k1 = quadrotor_dynamics(0, xn, u, params)
        k2 = quadrotor_dynamics(0, xn + 0.5 * dt * k1, u, params)
        k3 = quadrotor_dynamics(0, xn + 0.5 * dt * k2, u, params)
        k4 = quadrotor_dynamics(0, xn + dt * k3, u, params)
        xn = xn + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return xn
