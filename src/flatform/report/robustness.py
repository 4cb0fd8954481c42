"""``flatform reproduce robustness``: formation error vs noise, loss, delay, wind and mass mismatch.

Every axis is one row of :data:`AXES`: a scenario field path (the ``--set`` path), the
values it takes, extra overrides it needs (a wind intensity needs ``wind.kind = "dryden"``).
An axis whose field does not exist in this build (``faults.*``, ``plant.*`` before those
sections are merged) is skipped with one printed line; ``delay`` takes the first of its
fields that exists (``faults.delay_periods``, else the estimator's ``estimator.delay_periods``,
which only the distributed-reference feedforward reads).

Every method is one row of :data:`METHODS`, a base preset plus overrides (all on the
sec. 5.1 team: 4 agents on the ring of Figure 1, the 3 m circle):

- ``observer``: the paper's observer feedforward, its team-stable preset
  (``paper-simulation-stable/with-feedforward``);
- ``distributed``: the distributed reference estimator (``paper-simulation-distributed/exact``);
- ``none``: no feedforward (``paper-simulation-stable/without-feedforward``);
- ``cascaded``: the cascaded PD baseline (kp 2, kd 2.5 as ``hover-circle/cascaded``) fed by the
  distributed reference estimator;
- ``geometric``: the SE(3) law of Lee et al. 2010 fed by the distributed reference estimator
  (as ``aggressive-team/geometric-distributed``).

Each point (axis, value, method) runs ``seeds`` times with ``sim.seed = 0..seeds-1`` (noise,
wind turbulence and the initial position errors, ``team.initial.position_error_std`` =
:data:`INITIAL_ERROR_STD_M`, are drawn from it) and reports the mean, standard deviation, min
and max of ``formation_error_rms_after_settle_m`` over the seeds that completed (and how many
diverged). Runs of one shape (team size, timing, estimator orders) go to
:func:`~flatform.sim.engine.simulate_batch` as one batch.

Output folder: ``robustness.csv`` (one row per point), ``robustness.json`` (the same and the
settings), ``robustness_AXIS.png`` per axis, ``report.html`` (the table and the figures).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import math
import os
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np

from .._fileio import OutputClaim, atomic_write_bytes, atomic_write_text
from .._jsonutil import dumps

__all__ = ["Axis", "AXES", "METHODS", "INITIAL_ERROR_STD_M", "QUICK", "field_exists", "robustness_scenarios", "run_robustness", "reproduce_robustness"]


class Axis(NamedTuple):
    """One axis of the study: a scenario field and its values."""

    name: str  #: the axis' name (a file name part)
    fields: tuple[str, ...]  #: candidate field paths, the first that exists is used
    values: tuple[Any, ...]  #: values of the full run
    quick: tuple[Any, ...]  #: values of ``--quick``
    extra: dict[str, Any]  #: overrides the axis needs with every value
    label: str  #: x-axis label with unit


#: the rotor plant with nothing but its drag (no motor lag, no speed limit): the wind acts through the drag on v - w
_DRAG_ONLY = {"plant.kind": "rotors", "plant.motor_time_constant": 0.0, "plant.rotor_speed_max": float("inf")}
#: the rotor plant reduced to eq. (3) (no lag, no limit, no drag), so that a mass factor is the only mismatch
_RIGID_ONLY = {**_DRAG_ONLY, "plant.rotor_drag": [0.0, 0.0, 0.0], "plant.parasitic_drag": [0.0, 0.0, 0.0]}

#: the axes (switch one on by giving its field a section in the scenario schema)
AXES: tuple[Axis, ...] = (
    Axis("noise", ("sensors.position_noise_std",), (0.0, 0.005, 0.01, 0.02, 0.05), (0.0, 0.02), {}, "position noise std (m)"),
    Axis("loss", ("faults.packet_loss",), (0.0, 0.05, 0.1, 0.2, 0.3), (0.0, 0.2), {}, "packet loss probability"),
    Axis("delay", ("faults.delay_periods", "estimator.delay_periods"), (1, 2, 4, 8), (1, 4), {}, "message delay (control periods)"),
    Axis("wind", ("wind.speed_6m",), (1.0, 4.0, 7.7, 15.4), (4.0, 15.4), {"wind.kind": "dryden", **_DRAG_ONLY}, "Dryden W20, wind speed at 6 m (m/s)"),
    Axis("mismatch", ("plant.mass_factor",), (0.8, 0.9, 1.0, 1.1, 1.2), (0.9, 1.1), _RIGID_ONLY, "plant mass / controller's mass"),
)

_DISTRIBUTED = {"feedforward.mode": "distributed-reference"}
#: method -> (base preset, overrides)
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "observer": ("paper-simulation-stable/with-feedforward", {}),
    "distributed": ("paper-simulation-distributed/exact", {}),
    "none": ("paper-simulation-stable/without-feedforward", {}),
    "cascaded": (
        "paper-simulation-stable/with-feedforward",
        {
            "controller.law": "cascaded",
            "controller.cascaded.kp": 2.0,
            "controller.cascaded.kd": 2.5,
            "controller.cascaded.use_feedforward": True,
            **_DISTRIBUTED,
        },
    ),
    "geometric": ("paper-simulation-stable/with-feedforward", {"controller.law": "geometric", **_DISTRIBUTED}),
}

#: initial position error std (m) drawn per seed, so deterministic axes have a spread too
INITIAL_ERROR_STD_M = 0.05
#: the ``--quick`` settings (tests): seeds, duration (s), settle time (s), physics step (s)
QUICK = {"seeds": 2, "duration": 10.0, "settle_time": 5.0, "dt_physics": 0.02}
#: the full run's seeds
FULL_SEEDS = 5  # the full study: 325 runs of 100 s, 20 min wall measured on the shared 2-core machine (load ~11)

METRIC = "formation_error_rms_after_settle_m"


def field_exists(path: str) -> bool:
    """Whether a dotted scenario field path exists in this build's schema.

    Parameters
    ----------
    path : str
        E.g. ``"faults.packet_loss"``.

    Returns
    -------
    bool
    """
    from ..scenario import Scenario
    from ..scenario.paths import model_at

    parts = path.split(".")
    model = model_at(parts[:-1], Scenario)
    return model is not None and parts[-1] in model.model_fields


def _base(method: str, quick: bool) -> Any:
    from ..scenario import get_scenario

    preset, ov = METHODS[method]
    sc = get_scenario(preset)
    more: dict[str, Any] = {**ov}
    more["team.initial.position_error_std"] = INITIAL_ERROR_STD_M
    more["sim.record_estimates"] = False
    if quick:
        more.update({"sim.duration": QUICK["duration"], "sim.settle_time": QUICK["settle_time"], "sim.dt_physics": QUICK["dt_physics"]})
    return sc.with_overrides(more)


def robustness_scenarios(
    quick: bool = False, axes: tuple[Axis, ...] = AXES, methods: tuple[str, ...] | None = None, seeds: int | None = None, say: Callable[[str], None] = print
) -> list[tuple[dict[str, Any], Any]]:
    """Every run of the study: (its point, its scenario).

    Parameters
    ----------
    quick : bool
        The short settings (:data:`QUICK`).
    axes : tuple of Axis
        The axes (default :data:`AXES`); those whose fields do not exist are skipped (one line each).
    methods : tuple of str, optional
        Names of :data:`METHODS` (default: all).
    seeds : int, optional
        Seeds per point (default 2 quick, :data:`FULL_SEEDS` full).
    say : callable
        Where the skip lines go.

    Returns
    -------
    list of (dict, Scenario)
        The point: ``axis``, ``field``, ``value``, ``method``, ``seed``.
    """
    n_seeds = seeds or (QUICK["seeds"] if quick else FULL_SEEDS)
    methods = methods or tuple(METHODS)
    bases = {m: _base(m, quick) for m in methods}
    out = []
    for ax in axes:
        field = next((f for f in ax.fields if field_exists(f)), None)
        if field is None:
            say(f"robustness: axis {ax.name!r} skipped: {' / '.join(ax.fields)} is not a field of this build")
            continue
        for v in ax.quick if quick else ax.values:
            for m in methods:
                for s in range(n_seeds):
                    sc = bases[m].with_overrides({**ax.extra, field: v, "sim.seed": s})
                    out.append(({"axis": ax.name, "field": field, "value": v, "method": m, "seed": s}, sc))
    return out


def _shape(sc: Any) -> tuple:
    s = sc.sim
    orders = sc.estimator.orders if sc.feedforward.mode == "distributed-reference" else None
    return (sc.team.n_agents, s.duration, s.dt_physics, s.control_period, s.record_every, orders, sc.plant.kind)  # a batch shares its plant kind


def run_robustness(
    quick: bool = False, methods: tuple[str, ...] | None = None, seeds: int | None = None, say: Callable[[str], None] = print
) -> list[dict[str, Any]]:
    """Run the study and aggregate it per point.

    Parameters
    ----------
    quick, methods, seeds, say
        See :func:`robustness_scenarios`.

    Returns
    -------
    list of dict
        One per (axis, value, method): ``axis``, ``field``, ``value``, ``method``, ``seeds``,
        ``completed``, ``mean_m``, ``std_m``, ``min_m``, ``max_m`` (of
        ``formation_error_rms_after_settle_m`` over the completed seeds, m; NaN if none).
    """
    import warnings

    from ..errors import FlatformWarning
    from ..scenario.wind_model import wind_warnings
    from ..sim.engine import simulate_batch

    runs = robustness_scenarios(quick, methods=methods, seeds=seeds, say=say)
    if any(wind_warnings(sc) for _, sc in runs):
        say("robustness: " + wind_warnings(next(sc for _, sc in runs if wind_warnings(sc)))[0])
    groups: dict[tuple, list[int]] = {}
    for k, (_, sc) in enumerate(runs):
        groups.setdefault(_shape(sc), []).append(k)
    values: list[float] = [math.nan] * len(runs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FlatformWarning)
        for idx in groups.values():
            res = simulate_batch([runs[k][1] for k in idx])
            for j, k in enumerate(idx):
                m = res.run(j).metrics()
                values[k] = m[METRIC] if m["exit_status"] == "completed" else math.nan
    points: dict[tuple, dict[str, Any]] = {}
    for (pt, _), v in zip(runs, values):
        key = (pt["axis"], pt["value"], pt["method"])
        p = points.setdefault(key, {"axis": pt["axis"], "field": pt["field"], "value": pt["value"], "method": pt["method"], "_v": []})
        p["_v"].append(v)
    out = []
    for p in points.values():
        v = np.asarray(p.pop("_v"), dtype=float)
        ok = v[np.isfinite(v)]
        p.update(
            seeds=int(v.size),
            completed=int(ok.size),
            mean_m=float(ok.mean()) if ok.size else math.nan,
            std_m=float(ok.std(ddof=1)) if ok.size > 1 else (0.0 if ok.size else math.nan),
            min_m=float(ok.min()) if ok.size else math.nan,
            max_m=float(ok.max()) if ok.size else math.nan,
        )
        out.append(p)
    return out


_COLS = ("axis", "field", "value", "method", "seeds", "completed", "mean_m", "std_m", "min_m", "max_m")


def _figure(rows: list[dict[str, Any]], axis: Axis) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for m in dict.fromkeys(r["method"] for r in rows):
        rr = sorted((r for r in rows if r["method"] == m), key=lambda r: r["value"])
        x = [float(r["value"]) for r in rr]
        y = np.array([r["mean_m"] for r in rr])
        e = np.array([r["std_m"] for r in rr])
        ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=m)
    ax.set_yscale("log")
    ax.set_xlabel(axis.label)
    ax.set_ylabel("RMS formation error after settling (m)")
    ax.set_title(f"formation error vs {axis.name} ({rows[0]['field']}); mean +- std over seeds", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _html(rows: list[dict[str, Any]], figs: dict[str, bytes], settings: dict[str, Any], skipped: list[str]) -> str:
    from .html import _CSS

    head = "".join(f"<th>{html.escape(c)}</th>" for c in _COLS)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(r[c]))}</td>" for c in _COLS) + "</tr>" for r in rows)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>flatform robustness</title>',
        f"<style>{_CSS}</style></head><body><main>",
        "<h1>Robustness: formation error vs noise, loss, delay, wind, mass mismatch</h1>",
        f"<p>{html.escape(str(settings))}</p>",
    ]
    parts += [f'<p class="warn">{html.escape(s)}</p>' for s in skipped]
    for name, png in figs.items():
        b64 = base64.b64encode(png).decode("ascii")
        parts.append(f'<figure><img alt="{name}" src="data:image/png;base64,{b64}"><figcaption><b>{html.escape(name)}.</b></figcaption></figure>')
    parts += [f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>", "</main></body></html>"]
    return "\n".join(parts)


def reproduce_robustness(out: str | os.PathLike, quick: bool = False, seeds: int | None = None, say: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Run the study and write its folder (see the module docstring).

    Parameters
    ----------
    out : path-like
        The output folder (claimed before the first run, see :mod:`flatform._fileio`).
    quick : bool
        The short settings (:data:`QUICK`).
    seeds : int, optional
        Seeds per point.
    say : callable
        Progress and skip lines.

    Returns
    -------
    list of dict
        The points (see :func:`run_robustness`).
    """
    from .. import __version__

    skipped: list[str] = []

    def note(s: str) -> None:
        skipped.append(s)
        say(s)

    command = "flatform reproduce robustness" + (" --quick" if quick else "")
    with OutputClaim(out, command=command, version=__version__) as claim:
        rows = run_robustness(quick, seeds=seeds, say=note)
        figs = {}
        for ax in AXES:
            rr = [r for r in rows if r["axis"] == ax.name]
            if rr:
                figs[f"robustness_{ax.name}"] = _figure(rr, ax)
        settings = {
            "quick": quick,
            "seeds": seeds or (QUICK["seeds"] if quick else FULL_SEEDS),
            "methods": {k: v[0] for k, v in METHODS.items()},
            "metric": METRIC,
        }
        with claim.stage() as tmp:
            tmp = Path(tmp)
            buf = io.StringIO()
            w = csv.DictWriter(buf, _COLS)
            w.writeheader()
            w.writerows(rows)
            atomic_write_text(tmp / "robustness.csv", buf.getvalue())
            atomic_write_text(tmp / "robustness.json", dumps({"settings": settings, "skipped": skipped, "points": rows}))
            for name, png in figs.items():
                atomic_write_bytes(tmp / f"{name}.png", png)
            atomic_write_text(tmp / "report.html", _html(rows, figs, settings, skipped))
    return rows
