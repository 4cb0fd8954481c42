"""Design searches over the linear analysis (and the simulator): which controller and observer
bandwidths and feedforward mode give a stable team with a small predicted formation error
(:func:`design_search`), and which saturation bounds (33)-(34) fly best
(:func:`refine_by_simulation`). Above both the analysis and the simulator.

For ``feedforward.mode = "distributed-reference"`` the search also covers the distributed
reference estimator's fields (:data:`ESTIMATOR_GRID`: consensus gain, estimated orders,
prediction, hold; weighting and discretization on request), judged by the estimation
analysis (the estimator network's spectral radius, the team cascade's predicted steady
error with the exact law's hold nonlinearity); its rows within :data:`TIE_RELATIVE` of each
other go to the smaller message.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .analysis import analyze
from .analysis.jsonsafe import jsonify
from .analysis.model import FF_MODES, check_scenario
from .errors import FlatformError, ParameterError
from .scenario import Scenario

__all__ = ["design_search", "design_baseline", "refine_by_simulation", "parse_estimator_grid", "ESTIMATOR_GRID", "TIE_RELATIVE", "TRACKING_FRACTION", "tracks"]

#: a stable configuration *tracks* when its predicted steady formation error (the larger of the
#: continuous and sampled-data predictions, m) is at most this fraction of the reference's
#: amplitude (m, e.g. a circle's radius): above it the formation is stable but does not follow
#: the reference (an error of the size of the radius is no tracking at all)
TRACKING_FRACTION = 0.1

#: the estimator fields (``estimator.*``) :func:`design_search` tries for the
#: distributed-reference feedforward when no grid is given; also accepted: ``weighting``
#: ("upstream", "uniform"), ``discretization`` ("exact", "euler"). The message delay is the
#: link's, not a design choice: the scenario's is kept.
ESTIMATOR_GRID: dict[str, tuple[Any, ...]] = {
    "gain": (0.5, 1.0, 1.5),
    "orders": (5, 7, 9),
    "prediction": (True, False),
    "hold": ("mean", "sample"),
}
_ESTIMATOR_FIELDS = ("gain", "orders", "prediction", "hold", "weighting", "discretization")
#: distributed-reference rows whose predicted errors agree within this relative difference rank as
#: equal (then: noise gain, message size, estimator spectral radius)
TIE_RELATIVE = 0.01


def _positive_list(name: str, values: Any) -> list[float]:
    try:
        vals = [float(v) for v in values]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {values!r} must be a sequence of bandwidths (rad/s)") from None
    if not vals:
        raise ParameterError(f"{name} is empty; give at least one bandwidth (rad/s)")
    for k, v in enumerate(vals):
        if not math.isfinite(v) or v <= 0:
            raise ParameterError(f"{name}[{k}] = {v!r} must be a finite bandwidth > 0 (rad/s)")
    return vals


def _estimator_grid(scenario: Scenario, grid: dict[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """Every combination of the estimator grid as ``estimator.*`` overrides (validated once per value)."""
    g = dict(ESTIMATOR_GRID if grid is None else grid)
    combos: list[dict[str, Any]] = [{}]
    for name, values in g.items():
        if name not in _ESTIMATOR_FIELDS:
            raise ParameterError(f"estimator_grid[{name!r}] is not an estimator field; use one of {list(_ESTIMATOR_FIELDS)}")
        vals = list(values) if isinstance(values, (list, tuple)) else [values]
        if not vals:
            raise ParameterError(f"estimator_grid[{name!r}] is empty; give at least one value")
        for k, v in enumerate(vals):
            try:
                scenario.with_overrides({f"estimator.{name}": v})
            except FlatformError as exc:
                raise ParameterError(f"estimator_grid[{name!r}][{k}] = {v!r}: {exc}") from None
        combos = [{**c, f"estimator.{name}": v} for c in combos for v in vals]
    return combos


def parse_estimator_grid(items: Sequence[str] | None) -> dict[str, list[Any]] | None:
    """The ``--estimator FIELD=V1,V2`` options of ``flatform design`` as an ``estimator_grid``.

    Parameters
    ----------
    items : sequence of str or None
        E.g. ``["gain=0.5,1", "orders=7,9", "prediction=on,off"]`` (None: not given).

    Returns
    -------
    dict or None
        ``{field: values}`` with numbers as numbers and on/off/true/false as booleans; the
        fields not named keep :data:`ESTIMATOR_GRID`'s values; None when ``items`` is None.
    """
    if items is None:
        return None
    grid: dict[str, list[Any]] = {k: list(v) for k, v in ESTIMATOR_GRID.items()}

    def value(text: str) -> Any:
        t = text.strip()
        if t.lower() in ("true", "on", "yes"):
            return True
        if t.lower() in ("false", "off", "no"):
            return False
        for conv in (int, float):
            try:
                return conv(t)
            except ValueError:
                pass
        return t

    for item in items:
        name, sep, vals = str(item).partition("=")
        if not sep or not vals.strip():
            raise ParameterError(f"--estimator {item!r}: expected FIELD=V1,V2,... e.g. --estimator gain=0.5,1.0 (fields: {', '.join(_ESTIMATOR_FIELDS)})")
        if name.strip() not in _ESTIMATOR_FIELDS:
            raise ParameterError(f"--estimator {item!r}: {name.strip()!r} is not an estimator field; use one of {', '.join(_ESTIMATOR_FIELDS)}")
        grid[name.strip()] = [value(v) for v in vals.split(",") if v.strip()]
    return grid


def tracks(predicted_error: float | None, predicted_error_sampled: float | None, amplitude: float | None) -> bool:
    """Whether a stable configuration's predicted error is small enough to call it tracking.

    Parameters
    ----------
    predicted_error : float or None
        Steady formation-error amplitude of the continuous model, m (None: not available).
    predicted_error_sampled : float or None
        The same from the sampled-data loop, m.
    amplitude : float or None
        The reference's amplitude, m (``predicted_formation_error_detail["amplitude_m"]``).

    Returns
    -------
    bool
        True when both errors exist and the larger is at most :data:`TRACKING_FRACTION` times
        ``amplitude`` (a hover reference, amplitude 0, tracks with error 0).
    """
    if predicted_error is None or predicted_error_sampled is None or amplitude is None:
        return False
    return bool(max(predicted_error, predicted_error_sampled) <= TRACKING_FRACTION * amplitude)


def _row(r: Any, horizontal_only: bool) -> dict[str, Any]:
    """The numbers of one analysed configuration (without ``overrides`` and ``rank``)."""
    net = r.network
    pax = net["per_axis"]
    det = r.predicted_formation_error_detail or {}
    if horizontal_only:
        judged = [pax[a] for a in pax if a != "z"]
        pfe, pfe_s = det.get("horizontal_max_m"), det.get("sampled_horizontal_max_m")
        ng = (r.noise_gain_detail or {}).get("horizontal_total")
    else:
        judged = list(pax.values())
        pfe, pfe_s = r.predicted_formation_error, r.predicted_formation_error_sampled
        ng = r.noise_gain
    amp = det.get("amplitude_m")
    stable = all(p["stable"] and p["continuous_stable"] for p in judged)
    max_re = max(p["max_real_part"] for p in judged)
    row = {
        "stable": bool(stable),
        "max_real_part": max_re,
        "spectral_radius": max(p["spectral_radius"] for p in judged),
        "slowest_mode_time_constant_s": -1.0 / max_re if max_re < 0 else None,
        "predicted_formation_error": pfe,
        "predicted_formation_error_sampled": pfe_s,
        "reference_amplitude_m": amp,
        "tracks": bool(stable) and tracks(pfe, pfe_s, amp),
        "noise_gain": ng,
        "warnings": list(r.warnings),
    }
    if horizontal_only:
        row["altitude_stable"] = bool(pax["z"]["stable"] and pax["z"]["continuous_stable"])
    est = net.get("estimator")
    if est is not None:  # distributed-reference: the estimator's settings, its radius and the message size
        row["estimator"] = {k: est[k] for k in ("gain", "orders", "prediction", "hold", "weighting", "discretization", "delay_periods", "spectral_radius")}
    return row


def design_baseline(scenario: Scenario, *, horizontal_only: bool = False) -> dict[str, Any]:
    """The input scenario analysed as it is: the baseline row of a design table.

    Parameters
    ----------
    scenario : Scenario
        The scenario given to :func:`design_search`.
    horizontal_only : bool, optional
        As in :func:`design_search`.

    Returns
    -------
    dict
        ``rank = "base"``, ``overrides = {}``, the scenario's ``controller_bandwidth`` (None
        unless ``controller.gains.preset = "bandwidth"``), ``observer_bandwidth`` (None unless
        ``observer.gains = "bandwidth"``), ``ff_mode``, ``law``, and the numbers of a
        :func:`design_search` row (``stable`` may be False; predicted errors in m are None
        when the loop is unstable).
    """
    sc = check_scenario(scenario)
    r = analyze(sc, bounds=False)
    g, o = sc.controller.gains, sc.observer
    row = {
        "rank": "base",
        "overrides": {},
        "law": sc.controller.law,
        "controller_bandwidth": g.bandwidth if g.preset == "bandwidth" else None,
        "controller_gains": g.preset,
        "observer_bandwidth": o.bandwidth if o.gains == "bandwidth" else None,
        "observer_gains": o.gains,
        "ff_mode": sc.feedforward.mode,
        **_row(r, horizontal_only),
    }
    return jsonify(row)


def design_search(
    scenario: Scenario,
    controller_bandwidths: Sequence[float],
    observer_bandwidths: Sequence[float],
    ff_modes: Sequence[str] = ("none", "observer"),
    top: int = 10,
    *,
    horizontal_only: bool = False,
    rank_by: str = "continuous",
    estimator_grid: dict[str, Sequence[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Grid search over flatness-controller and observer bandwidths and feedforward modes.

    Each candidate is ``scenario.with_overrides`` of ``controller.gains.preset =
    "bandwidth"``, ``controller.gains.bandwidth``, ``observer.gains = "bandwidth"``,
    ``observer.bandwidth`` and ``feedforward.mode`` (plus ``controller.law =
    "small-angle"`` if the scenario uses the cascaded baseline). Modes that do not use the
    observer ("none", "ideal") are evaluated once per controller bandwidth. Only
    configurations whose sampled-data network is stable (and whose continuous model is
    stable) on every axis, altitude included, are kept; they are ranked by
    ``predicted_formation_error`` then ``noise_gain``; distributed-reference rows whose errors
    agree within :data:`TIE_RELATIVE` rank equal and go by the estimator's orders (the message
    size), then its spectral radius (the faster one). The mode "distributed-reference" is tried
    with every combination of ``estimator_grid`` (the estimator network must be stable too).

    Parameters
    ----------
    scenario : Scenario
        Base configuration (graph, reference, control period...).
    controller_bandwidths : sequence of float
        X/Y chain bandwidths (rad/s): all four poles at ``-omega``.
    observer_bandwidths : sequence of float
        Observer bandwidths (rad/s): all five poles at ``-omega``.
    ff_modes : sequence of str
        Feedforward modes among "none", "observer", "observer-saturated", "ideal",
        "distributed-reference".
    top : int
        Number of configurations returned.
    horizontal_only : bool, optional
        Judge stability and rank on the horizontal axes only, ignoring the altitude loop
        (useful to see what the X/Y design allows when Z^d is held constant instead of
        coming from the guidance); rows then carry ``altitude_stable``.
    rank_by : {"continuous", "sampled"}, optional
        Which predicted formation error ranks the rows: the continuous model's
        (``predicted_formation_error``, default) or the sampled-data loop's
        (``predicted_formation_error_sampled``, closer to the simulator for fast loops).
    estimator_grid : dict, optional
        For "distributed-reference": ``{field: values}`` over the fields ``gain`` (0, 2],
        ``orders`` 1..12, ``prediction`` bool, ``hold`` "mean"/"sample", ``weighting``
        "upstream"/"uniform", ``discretization`` "exact"/"euler" (the ``estimator.*`` scenario
        fields); default :data:`ESTIMATOR_GRID`. A value the scenario rejects raises
        :class:`~flatform.errors.ParameterError` naming it.

    Returns
    -------
    list of dict
        Best first: ``rank``, ``overrides`` (dotted paths), ``controller_bandwidth``,
        ``observer_bandwidth`` (None for modes without observer), ``ff_mode``, ``stable``,
        ``max_real_part``, ``spectral_radius``, ``slowest_mode_time_constant_s``,
        ``predicted_formation_error`` and ``predicted_formation_error_sampled`` (m),
        ``reference_amplitude_m``, ``tracks`` (stable *and* tracking: see
        :data:`TRACKING_FRACTION`; a stable row may have ``tracks = False``), ``noise_gain``,
        ``warnings``; distributed-reference rows also ``estimator`` (gain, orders, prediction,
        hold, weighting, discretization, delay_periods, spectral_radius). The input scenario
        itself is :func:`design_baseline`.
    """
    sc = check_scenario(scenario)
    cbs = _positive_list("controller_bandwidths", controller_bandwidths)
    obs_bw = _positive_list("observer_bandwidths", observer_bandwidths)
    modes = list(ff_modes)
    if not modes:
        raise ParameterError("ff_modes is empty; give e.g. ('none', 'observer')")
    for k, m in enumerate(modes):
        if m not in FF_MODES:
            raise ParameterError(f"ff_modes[{k}] = {m!r} is unknown; use one of {FF_MODES}")
    if isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < 1:
        raise ParameterError(f"top = {top!r} must be a positive integer")
    if rank_by not in ("continuous", "sampled"):
        raise ParameterError(f"rank_by = {rank_by!r} must be 'continuous' or 'sampled'")
    est_grid = _estimator_grid(sc, estimator_grid) if "distributed-reference" in modes else [{}]
    rows: list[dict[str, Any]] = []
    for cb in cbs:
        for mode in dict.fromkeys(modes):
            uses_obs = mode in ("observer", "observer-saturated")
            for ob, est in [(o, e) for o in (obs_bw if uses_obs else [None]) for e in (est_grid if mode == "distributed-reference" else [{}])]:
                ov: dict[str, Any] = {"controller.gains.preset": "bandwidth", "controller.gains.bandwidth": cb, "feedforward.mode": mode, **est}
                if sc.controller.law == "cascaded":
                    ov["controller.law"] = "small-angle"
                if ob is not None:
                    ov["observer.gains"] = "bandwidth"
                    ov["observer.bandwidth"] = ob
                try:
                    var = sc.with_overrides(ov)
                    r = analyze(var, bounds=False)
                except (FlatformError, ValueError):
                    continue
                nums = _row(r, horizontal_only)
                if not nums["stable"] or nums["predicted_formation_error"] is None or nums["predicted_formation_error_sampled"] is None:
                    continue
                rows.append({"overrides": ov, "controller_bandwidth": cb, "observer_bandwidth": ob, "ff_mode": mode, **nums})
    key = "predicted_formation_error" if rank_by == "continuous" else "predicted_formation_error_sampled"

    def first(d: dict[str, Any]) -> float:  # distributed-reference rows within TIE_RELATIVE rank equal (the bucket's edge)
        v = d[key]
        if "estimator" not in d or v <= 0:
            return v
        return (1.0 + TIE_RELATIVE) ** math.floor(math.log(v) / math.log1p(TIE_RELATIVE))

    rows.sort(
        key=lambda d: (
            first(d),
            math.inf if d["noise_gain"] is None else d["noise_gain"],
            d.get("estimator", {}).get("orders", 0),
            d.get("estimator", {}).get("spectral_radius", 0.0),  # then the faster estimator
            d[key],
        )
    )
    out = rows[: int(top)]
    for k, d in enumerate(out, 1):
        d["rank"] = k
    return jsonify(out)


def refine_by_simulation(
    scenario: Scenario,
    configurations: Sequence[dict[str, Any]],
    bounds_candidates: Sequence[Sequence[float]],
    t_convergence: float | None = None,
    top: int | None = None,
) -> list[dict[str, Any]]:
    """Choose the saturation bounds (33)-(34) of stable configurations by simulation.

    The linear analysis takes the saturation as inactive, so it cannot rank bounds; this
    runs the full nonlinear simulator for every (configuration, bounds) pair and ranks by
    the simulated RMS formation error after ``sim.settle_time``.

    Parameters
    ----------
    scenario : Scenario
        The base scenario (as given to :func:`design_search`).
    configurations : sequence of dict
        Rows of :func:`design_search` (their ``overrides`` are applied).
    bounds_candidates : sequence of (b1, b2, b3, b4)
        Saturation bounds to try (``inf`` for no bound), m/s .. m/s^4.
    t_convergence : float, optional
        T_convergence of (34), s; default: the scenario's.
    top : int, optional
        Keep this many rows.

    Returns
    -------
    list of dict
        Each row: ``overrides`` (the configuration's plus ``feedforward.bounds`` and
        ``feedforward.mode = "observer-saturated"`` for observer rows), ``bounds``,
        ``simulated_rms_after_settle_m``, ``simulated_max_after_settle_m``,
        ``exit_status``, the analysis numbers of the configuration, and ``tracks`` (the
        configuration tracks, the run completed and its simulated error is at most
        :data:`TRACKING_FRACTION` of the reference's amplitude); sorted by simulated
        error (diverged runs last).
    """
    from .sim import simulate  # downward: design is above the simulator

    if not bounds_candidates:
        raise ParameterError("bounds_candidates is empty; give at least one (b1, b2, b3, b4)")
    cands = []
    for k, b in enumerate(bounds_candidates):
        bb = tuple(float(v) for v in b)
        if len(bb) != 4 or any(math.isnan(v) or v < 0 for v in bb):
            raise ParameterError(f"bounds_candidates[{k}] = {list(b)!r} must be 4 numbers >= 0 (inf for no bound)")
        cands.append(bb)
    rows: list[dict[str, Any]] = []
    for cfg in configurations:
        ov = dict(cfg["overrides"])
        tries = cands if cfg.get("ff_mode") == "observer" else [None]
        for b in tries:
            o = dict(ov)
            if b is not None:
                o["feedforward.mode"] = "observer-saturated"
                o["feedforward.bounds"] = list(b)
                if t_convergence is not None:
                    o["feedforward.t_convergence"] = float(t_convergence)
            res = simulate(scenario.with_overrides(o))
            m = res.metrics()
            rows.append(
                {
                    "overrides": o,
                    "ff_mode": cfg.get("ff_mode"),
                    "controller_bandwidth": cfg.get("controller_bandwidth"),
                    "observer_bandwidth": cfg.get("observer_bandwidth"),
                    "bounds": None if b is None else list(b),
                    "exit_status": res.status,
                    "simulated_rms_after_settle_m": m["formation_error_rms_after_settle_m"],
                    "simulated_max_after_settle_m": m["formation_error_max_after_settle_m"],
                    "predicted_formation_error_sampled": cfg.get("predicted_formation_error_sampled"),
                    "reference_amplitude_m": cfg.get("reference_amplitude_m"),
                    # tracking by the analysis and by the run: completed, simulated error within the fraction
                    "tracks": bool(cfg.get("tracks"))
                    and str(res.status) == "completed"
                    and cfg.get("reference_amplitude_m") is not None
                    and math.isfinite(m["formation_error_rms_after_settle_m"])
                    and m["formation_error_rms_after_settle_m"] <= TRACKING_FRACTION * cfg["reference_amplitude_m"],
                }
            )
    rows.sort(
        key=lambda d: (d["exit_status"] != "completed", d["simulated_rms_after_settle_m"] if math.isfinite(d["simulated_rms_after_settle_m"]) else math.inf)
    )
    out = rows[: int(top)] if top else rows
    for k, d in enumerate(out, 1):
        d["rank"] = k
    # JSON-safe numbers, but the overrides keep inf so they can be applied again
    return [dict(jsonify(d), overrides=d["overrides"]) for d in out]
