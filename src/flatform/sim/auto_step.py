"""``sim.dt_physics = "auto"``: the largest RK4 step whose formation-metric error stays below a tolerance.

The rule (step doubling on a pilot run). Candidates are ``h_j = T / 2^j`` (T the control
period, j = 0, 1, ...; every one divides T) down to :data:`AUTO_MIN_STEP` (the work-precision
study's reference step, 0.1 ms). The pilot is the scenario's first ``min(duration,
AUTO_PILOT_S)`` seconds (the start, where the formation converges and the derivatives are
largest), run at h_j and h_{j+1}; the error of the positions at h_j is estimated as

    err(h_j) = AUTO_SAFETY * max_{k, i} |p_i(t_k; h_j) - p_i(t_k; h_{j+1})|

(Richardson: RK4's global error is C h^4, so ``p(h) - p(h/2) = (15/16) (p(h) - p_exact)``;
the factor :data:`AUTO_SAFETY` = 2 > 16/15 leaves a margin for steps not yet in the asymptotic
range). The first h_j with ``err(h_j) <= sim.dt_physics_tolerance`` is chosen. Why the
positions: every formation metric (eq. 28, ``e_i = p_i - r - d_i0`` and its RMS or max over
samples and agents) moves by at most the largest position change, ``|rms(a) - rms(b)| <=
max |a - b|``, so a position error below the tolerance keeps every metric error below it.

Cost: two short pilot runs for a smooth plant (the ideal plant of eq. (3) under the paper's
laws is in the asymptotic range at T: the study in ``benchmarks/README.md`` measured metric
errors below 1e-8 m at T = 20 ms), one more per halving for a stiffer one (motor dynamics).
The pilot's choice is memoized per scenario. What it cannot see: a manoeuvre after the pilot
that is much more violent than the start (raise :data:`AUTO_PILOT_S` or set the step).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

__all__ = ["AUTO_PILOT_S", "AUTO_SAFETY", "AUTO_MIN_STEP", "candidate_steps", "resolve_dt_physics", "resolve_built"]

#: pilot length, s (or the whole run when shorter)
AUTO_PILOT_S = 5.0
#: error estimate = AUTO_SAFETY x |p(h) - p(h / 2)| (16/15 asymptotically)
AUTO_SAFETY = 2.0
#: the finest step tried, s
AUTO_MIN_STEP = 1e-4


def candidate_steps(control_period: float, min_step: float = AUTO_MIN_STEP) -> list[float]:
    """The steps tried, largest first: T / 2^j down to ``min_step``.

    Parameters
    ----------
    control_period : float
        T, s.
    min_step : float
        Smallest step, s (the last candidate is the first T / 2^j <= min_step ... at least T).

    Returns
    -------
    list of float
        s; T / 2^j for j = 0, 1, ... while T / 2^j >= min_step (T itself always).
    """
    out = [control_period]
    while out[-1] / 2 >= min_step * (1 - 1e-9):
        out.append(out[-1] / 2)
    return out


def _pilot_positions(sc: Any, dt: float, simulate: Callable[[Any], Any]) -> np.ndarray:
    s = sc.model_copy(
        update={
            "sim": sc.sim.model_copy(update={"dt_physics": dt, "duration": min(sc.sim.duration, AUTO_PILOT_S), "record_every": 1, "record_estimates": False})
        }
    )
    res = simulate(s)
    p = np.asarray(res.dataset["states"].values[..., :3], dtype=float)
    return p


def _error(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return math.inf  # diverged (a shorter record) or non-finite: not accurate
    return AUTO_SAFETY * float(np.max(np.abs(a - b))) if a.size else 0.0


def resolve_dt_physics(sc: Any, simulate: Callable[[Any], Any]) -> tuple[float, list[tuple[float, float]]]:
    """The step ``sim.dt_physics = "auto"`` picks for a scenario (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        With ``sim.dt_physics = "auto"`` (a number is returned as it is) and
        ``sim.dt_physics_tolerance`` (m).
    simulate : callable
        Runs a scenario and returns its Result (:func:`flatform.sim.engine.simulate`; passed
        in so this module stays below the engine).

    Returns
    -------
    dt : float
        The chosen RK4 step, s (a divisor T / 2^j of the control period).
    trail : list of (float, float)
        (step s, estimated position error m) of each candidate tried.
    """
    if sc.sim.dt_physics != "auto":
        return float(sc.sim.dt_physics), []
    key = sc.model_dump_json()  # the scenario's value (inf bounds become null: still one key per value)
    if key not in _CACHE:
        if len(_CACHE) >= 64:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _resolve(sc, simulate)
    dt, trail = _CACHE[key]
    return dt, list(trail)


#: chosen steps by scenario value (64 at most, oldest dropped first)
_CACHE: dict[str, tuple[float, list[tuple[float, float]]]] = {}


def _resolve(sc: Any, simulate: Callable[[Any], Any]) -> tuple[float, list[tuple[float, float]]]:
    tol = sc.sim.dt_physics_tolerance
    steps = candidate_steps(sc.sim.control_period)
    trail: list[tuple[float, float]] = []
    prev = _pilot_positions(sc, steps[0], simulate)
    for h, h2 in zip(steps, steps[1:]):
        nxt = _pilot_positions(sc, h2, simulate)
        err = _error(prev, nxt)
        trail.append((h, err))
        if err <= tol:
            return h, trail
        prev = nxt
    return steps[-1], trail


def resolve_built(built: list[Any], simulate: Callable[[Any], Any]) -> list[Any]:
    """The plans with ``sim.dt_physics = "auto"`` replaced by the chosen step (one for a batch: the smallest).

    Parameters
    ----------
    built : list of BuiltScenario
        The runs.
    simulate : callable
        Runs a scenario (see :func:`resolve_dt_physics`).

    Returns
    -------
    list of BuiltScenario
        The same objects when no run asks for "auto"; else copies whose scenario has the step.
    """
    auto = [b for b in built if b.scenario.sim.dt_physics == "auto"]
    if not auto:
        return built
    dt = min(resolve_dt_physics(b.scenario, simulate)[0] for b in auto)
    out = []
    for b in built:
        if b.scenario.sim.dt_physics == "auto":
            sc = b.scenario
            b = dataclasses.replace(b, scenario=sc.model_copy(update={"sim": sc.sim.model_copy(update={"dt_physics": dt})}))
        out.append(b)
    return out
