"""One-command reproduction: run a preset's variants and write data, figures and a report.

``flatform reproduce NAME --out DIR`` writes into DIR:

- ``metrics.json``: ``{"scenario": NAME, "faithful": bool, "variants": {VARIANT: {...}}}``;
- ``VARIANT.nc``: the run's data (NetCDF, :class:`~flatform.results.Result`);
- PNG figures (:func:`flatform.report.plots.figure_specs`: formation error on linear and log
  axes, inter-distances and their errors, altitudes, tilt; per variant XY paths, inputs and
  observer estimates vs truth), always drawn from the data;
- ``report.md``: the numbers and what they mean;
- ``report.html``: the same and every figure, all variants on one self-contained page.

DIR is never half-written and flatform never deletes a file it did not write there: the
rules (a marker file, a lock, a staging folder swapped in) are in :mod:`flatform._fileio`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

from .._fileio import OutputClaim, atomic_write_text
from .._jsonutil import dumps
from ..results import Result
from ..results.metrics import ALL_LEADERS_SOURCE
from ..scenario import ReproductionPreset, get_reproduction

__all__ = [
    "ALL_LEADERS_SOURCE",
    "ERROR_GROWTH_LIMIT",
    "analyze_safely",
    "comparison_table",
    "error_growing",
    "reproduce",
    "rewrite_report",
    "write_reproduction",
]


#: a completed run whose last-quarter RMS formation error exceeds this multiple of the quarter
#: before is reported as "completed, error growing" (report.md and the console line)
ERROR_GROWTH_LIMIT = 1.2


def error_growing(metrics: dict[str, Any]) -> bool:
    """Whether a completed run's formation error is still growing (see :data:`ERROR_GROWTH_LIMIT`).

    Parameters
    ----------
    metrics : dict
        ``Result.metrics()`` of a single run (or one variant of ``metrics.json``): its
        ``exit_status`` and ``error_growth_ratio`` (last-quarter RMS / previous-quarter RMS).

    Returns
    -------
    bool
        True if the run completed and the ratio exceeds the limit.
    """
    g = metrics.get("error_growth_ratio")
    return metrics.get("exit_status") == "completed" and isinstance(g, float) and g > ERROR_GROWTH_LIMIT


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        return f"{v:.{nd}g}" if abs(v) < 1 or abs(v) >= 1e4 else f"{v:.{nd}f}"  # millimetres keep 3 digits
    return str(v)


def _variant_metrics(res: Result) -> dict[str, Any]:
    m = res.metrics()
    keep = {
        "exit_status": m["exit_status"],
        "exit_reason": m["exit_reason"],
        "t_end_s": m["t_end_s"],
        "formation_error_rms_m": m["formation_error_rms_m"],
        "formation_error_max_m": m["formation_error_max_m"],
        "formation_error_rms_after_settle_m": m["formation_error_rms_after_settle_m"],
        "formation_error_max_after_settle_m": m["formation_error_max_after_settle_m"],
        "settle_time_s": m["settle_time_s"],
        "formation_settle_time_s": m.get("formation_settle_time_s"),
        "formation_settle_threshold_m": m.get("formation_settle_threshold_m", math.nan),
        "inter_distance_error_rms_m": m.get("inter_distance_error_rms_m", math.nan),
        "inter_distance_error_max_m": m.get("inter_distance_error_max_m", math.nan),
        "inter_distance": m["inter_distance"],
        "altitude_error_rms_m": m["altitude_error_rms_m"],
        "altitude_error_max_m": m["altitude_error_max_m"],
        "lag_s": m["lag_s"],
        "max_tilt_deg": m["max_tilt_deg"],
        "saturation_fraction": m["saturation_fraction"],
        "error_growth_ratio": m.get("error_growth_ratio", math.nan),
        "per_agent": m["per_agent"],
        "wall_time_s": float(res.dataset.attrs["wall_time_s"]),
    }
    keep["feedforward_source"], keep["law"] = m["feedforward_source"], m["law"]
    if "messages" in m:
        keep["messages"] = m["messages"]
    if "events" in m:  # faults (issue 14)
        keep["events"] = m["events"]
    for k in ("rotor_saturation_fraction", "rotor_saturation_fraction_max"):  # the rotor plant (issue 14)
        if k in m:
            keep[k] = m[k]
    return keep


def analyze_safely(sc: Any) -> dict[str, Any] | None:
    """``flatform.analysis.analyze(sc)``, or what went wrong; never raises.

    Parameters
    ----------
    sc : Scenario
        A valid scenario.

    Returns
    -------
    dict or None
        The analysis; ``{"error": "Type: message"}`` if it failed; None if the analysis
        module is unavailable.
    """
    try:
        from ..analysis import analyze
    except ImportError:
        return None
    try:
        return analyze(sc).to_dict()
    except Exception as exc:  # the analysis must never stop a reproduction
        return {"error": f"{type(exc).__name__}: {exc}"}


def write_reproduction(
    out: Path, preset: ReproductionPreset, results: Sequence[tuple[str, Result]], analyses: dict[str, Any], html: bool = True
) -> dict[str, Any]:
    """Write data, figures, metrics.json, report.md and report.html into ``out`` (an existing folder).

    Parameters
    ----------
    out : Path
        The folder to write into (a staging folder of :class:`flatform._fileio.OutputClaim`).
    preset : ReproductionPreset
        What was run (name, description, faithfulness, the paper's figures it matches).
    results : sequence of (str, Result)
        ``(variant name, result)`` of every variant run, in order.
    analyses : dict
        Variant name -> :func:`analyze_safely` of its scenario.
    html : bool, optional
        Also write ``report.html`` (``flatform run --no-report`` does not).

    Returns
    -------
    dict
        The content of ``metrics.json``: ``scenario``, ``faithful``, ``description`` and
        ``variants`` (variant -> metrics in SI units, with its ``analysis``).
    """
    out = Path(out)
    variants = {}
    for name, res in results:
        res.save(out / f"{name}.nc")
        variants[name] = _variant_metrics(res)
        variants[name]["analysis"] = analyses.get(name)
    metrics = {
        "scenario": preset.name,
        "faithful": preset.faithful,
        "description": preset.description,
        "variants": variants,
    }
    atomic_write_text(out / "metrics.json", dumps(metrics))
    _write_reports(out, preset, metrics, list(results), analyses, html=html)
    return metrics


def _write_reports(
    out: Path, preset: ReproductionPreset, metrics: dict[str, Any], results: list[tuple[str, Result]], analyses: dict[str, Any], html: bool = True
) -> list[Path]:
    """Figures (drawn from the data), report.md and report.html of a reproduction; the paths written."""
    from .html import render_reproduction_html
    from .plots import draw_figures

    figs = draw_figures(results, prefix=f"{preset.name} / ", out=out)
    scenarios = {name: _scenario_of(preset, name, res) for name, res in results}
    notes = _meaning(preset, metrics, scenarios)
    atomic_write_text(out / "report.md", _report_md(preset, metrics, [f.filename for f in figs if f.png], notes))
    written = [out / f.filename for f in figs if f.png] + [out / "report.md"]
    if html:
        heads, rows = _table(metrics)
        page = render_reproduction_html(
            preset.name,
            preset.description,
            preset.faithful,
            preset.figures_like,
            [(name, scenarios[name], res, analyses.get(name)) for name, res in results],
            (heads, rows),
            notes,
            figs,
            comparison=(*comparison_table(metrics), _comparison_caption(metrics)),
        )
        atomic_write_text(out / "report.html", page)
        written.append(out / "report.html")
    return written


def _scenario_of(preset: ReproductionPreset, name: str, res: Result) -> Any:
    try:
        return res.scenario
    except Exception:  # noqa: BLE001 - a dataset without its scenario: the preset's
        return preset.scenario(name)


def rewrite_report(folder: str | os.PathLike) -> list[Path]:
    """Redraw the figures and rewrite ``report.md`` and ``report.html`` of an output folder.

    Everything is drawn again from the folder's data (``VARIANT.nc`` of every variant in its
    ``metrics.json``); ``metrics.json`` and the data are not touched. A folder of
    ``flatform run`` (one variant, ``run``) gets the single-run page of
    :func:`flatform.report.write_html_report`; a reproduction gets one page over all variants.

    Parameters
    ----------
    folder : path-like
        An output folder of ``flatform run``, ``reproduce`` or ``demo``.

    Returns
    -------
    list of Path
        The files written (figures, ``report.md``, ``report.html``).

    Raises
    ------
    flatform.errors.ScenarioError
        No ``metrics.json`` or a variant's ``.nc`` file is missing.
    """
    import json

    from ..errors import ScenarioError
    from ..scenario import reproduction_presets
    from .html import write_html_report

    folder = Path(folder)
    try:
        metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
        names = list(metrics["variants"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(
            f"{str(folder)!r}: no readable metrics.json ({type(exc).__name__}); give an output folder of `flatform run` or `flatform reproduce`"
        ) from exc
    missing = [v for v in names if not (folder / f"{v}.nc").exists()]
    if missing:
        raise ScenarioError(f"{str(folder)!r}: metrics.json lists {names} but {[f'{v}.nc' for v in missing]} is missing")
    results = [(v, Result.load(folder / f"{v}.nc")) for v in names]
    known = reproduction_presets().get(metrics.get("scenario", ""))
    base = results[0][1].scenario
    preset = (
        known
        if known is not None and set(names) <= set(known.variants)
        else ReproductionPreset(
            str(metrics.get("scenario", base.name)), str(metrics.get("description", "")), bool(metrics.get("faithful", False)), base, {v: {} for v in names}
        )
    )
    analyses = {v: analyze_safely(res.scenario) for v, res in results}
    paths = _write_reports(folder, preset, metrics, results, analyses)
    if names == ["run"]:  # flatform run's folder: its single-run page
        paths.append(write_html_report(folder, results[0][1].scenario, results[0][1], analyses["run"]))
    return list(dict.fromkeys(paths))


_COLS = [
    ("exit", "exit_status"),
    ("t_end [s]", "t_end_s"),
    ("RMS err [m]", "formation_error_rms_m"),
    ("max err [m]", "formation_error_max_m"),
    ("RMS err after settle [m]", "formation_error_rms_after_settle_m"),
    ("max err after settle [m]", "formation_error_max_after_settle_m"),
    ("inter-dist RMS [m]", "inter_distance_error_rms_m"),
    ("lag [s]", "lag_s"),
    ("max tilt [deg]", "max_tilt_deg"),
    ("saturated", "saturation_fraction"),
]


def _table(metrics: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The summary table: headers and one row of formatted cells per variant."""
    heads = ["variant"] + [c for c, _ in _COLS]
    rows = [[name] + [_fmt(m.get(k)) for _, k in _COLS] for name, m in metrics["variants"].items()]
    return heads, rows


def _settle_cell(m: dict[str, Any]) -> str:
    ts = m.get("formation_settle_time_s")
    if isinstance(ts, (int, float)) and math.isfinite(ts):
        return f"{ts:.2f}"
    return "never" if m.get("exit_status") == "completed" and "formation_settle_time_s" in m else "n/a"


def _messages_cells(m: dict[str, Any]) -> tuple[str, str]:
    msg = m.get("messages")
    if not isinstance(msg, dict):
        return "-", "-"

    def g(x: Any) -> str:
        return f"{x:g}" if isinstance(x, (int, float)) else "-"

    return g(msg.get("messages_per_s_per_agent")), g(msg.get("bytes_per_s_per_agent"))


def _order_of_laws(laws: Sequence[str]) -> list[str]:
    """Laws in order of appearance, the exact law (14)-(15) first (the baseline of the ratios)."""
    seen = list(dict.fromkeys(laws))
    return sorted(seen, key=lambda law: (law != "exact", seen.index(law)))


def comparison_table(metrics: dict[str, Any], scenario: str | None = None) -> tuple[list[str], list[list[str]]]:
    """The comparison table of a reproduction: one row per variant, grouped by feedforward source.

    Rows keep the preset's order of sources (first appearance); within a source the exact
    law comes first and the other laws follow, each with its RMS error after settling as a
    multiple of the exact law's for the same source (the exact vs small-angle comparison).

    Parameters
    ----------
    metrics : dict
        The content of ``metrics.json`` (:func:`write_reproduction`); variants without a
        ``feedforward_source`` or ``law`` (an older file) show "?".
    scenario : str, optional
        Prepend a "scenario" column holding this name (tables over several presets).

    Returns
    -------
    (list of str, list of list of str)
        Headers and the formatted rows. Columns: variant, feedforward source, law, exit,
        RMS and max formation error after ``settle_time_s`` (m), settle time (s,
        ``formation_settle_time_s``: "never" if the error does not stay below the threshold),
        max tilt (deg), RMS relative to the exact law, messages/s and bytes/s per agent
        ("-" without estimator messages).
    """
    v = metrics["variants"]
    heads = (["scenario"] if scenario is not None else []) + [
        "variant",
        "feedforward source",
        "law",
        "exit",
        "RMS err after settle [m]",
        "max err after settle [m]",
        "settle time [s]",
        "max tilt [deg]",
        "RMS / exact law",
        "messages/s per agent",
        "bytes/s per agent",
    ]
    sources = list(dict.fromkeys(str(m.get("feedforward_source", "?")) for m in v.values()))
    rows = []
    for src in sources:
        group = [(n, m) for n, m in v.items() if str(m.get("feedforward_source", "?")) == src]
        laws = _order_of_laws([str(m.get("law", "?")) for _, m in group])
        group.sort(key=lambda nm: laws.index(str(nm[1].get("law", "?"))))
        base = next((m for _, m in group if m.get("law") == "exact"), None)
        for n, m in group:
            e = m.get("formation_error_rms_after_settle_m")
            b = base.get("formation_error_rms_after_settle_m") if base is not None else None
            ok = all(isinstance(x, float) and math.isfinite(x) for x in (e, b)) and b > 0
            ratio = f"{e / b:.3g}x" if ok and m is not base else ("1x" if ok else "-")
            msgs, nbytes = _messages_cells(m)
            rows.append(
                ([scenario] if scenario is not None else [])
                + [
                    n,
                    src,
                    str(m.get("law", "?")),
                    str(m.get("exit_status", "?")),
                    _fmt(e),
                    _fmt(m.get("formation_error_max_after_settle_m")),
                    _settle_cell(m),
                    _fmt(m.get("max_tilt_deg")),
                    ratio,
                    msgs,
                    nbytes,
                ]
            )
    return heads, rows


def _comparison_caption(metrics: dict[str, Any]) -> str:
    """What the comparison table's columns mean (Markdown-free plain text)."""
    from ..results.metrics import SETTLE_FLOOR_M, SETTLE_FRACTION

    v = metrics["variants"]
    settle = next(iter(v.values()))["settle_time_s"] if v else math.nan
    thr = sorted(
        {
            round(m["formation_settle_threshold_m"], 6)
            for m in v.values()
            if isinstance(m.get("formation_settle_threshold_m"), float) and math.isfinite(m["formation_settle_threshold_m"])
        }
    )
    return (
        f"Errors: planar formation error of eq. (28), RMS and max over all agents for t >= {settle:g} s. "
        f"Settle time: the first time after which the worst agent's planar error stays below "
        f"{SETTLE_FRACTION:.0%} of the reference's planar amplitude (at least {SETTLE_FLOOR_M * 100:g} cm"
        + (f"; here {', '.join(dict.fromkeys(f'{x:.3g}' for x in thr))} m" if thr else "")
        + ") to the end of the run; 'never' if it does not. "
        f"'{ALL_LEADERS_SOURCE}': all agents are leaders, so each one's estimate is r itself (the floor of the "
        "distributed-reference estimator). RMS / exact law: the RMS error after settling over that of the "
        "exact law (14)-(15) with the same feedforward source. Messages: what each agent broadcasts "
        "(the estimator's messages; '-' in the modes that exchange none beyond positions)."
    )


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def _differences(a: Any, b: Any) -> dict[str, tuple[Any, Any]]:
    """Scenario fields (dotted paths) that differ between two scenarios, name and description aside."""
    try:
        fa, fb = _flat(a.model_dump(mode="json")), _flat(b.model_dump(mode="json"))
    except Exception:  # noqa: BLE001 - no comparison rather than no report
        return {}
    skip = {"name", "description"}
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if k not in skip and fa.get(k) != fb.get(k)}


def _count(n: int) -> str:
    return {1: "The run", 2: "Both variants"}.get(n, f"All {n} variants")


def _meaning(preset: ReproductionPreset, metrics: dict[str, Any], scenarios: dict[str, Any]) -> list[str]:
    """ "What the numbers mean": Markdown lines (``- `` starts a list item) for any preset.

    Covers every variant that did not complete, the paper's feedforward claim (when the
    preset has ``with-feedforward`` and ``without-feedforward``), each pair of variants that
    differ in one scenario field, a ranking of three or more, and errors still growing.
    """
    v = metrics["variants"]
    names = list(v)
    done = [n for n in names if v[n]["exit_status"] == "completed"]
    settle = next(iter(v.values()))["settle_time_s"] if v else math.nan

    def err(n: str) -> tuple[float, str]:
        a = v[n].get("formation_error_rms_after_settle_m")
        if isinstance(a, float) and math.isfinite(a):
            return a, "after settling"
        return v[n]["formation_error_rms_m"], "over the whole run"

    def both(a: str, b: str) -> tuple[float, float, str]:
        ea, la = err(a)
        eb, lb = err(b)
        if la != lb:
            ea, eb, la = v[a]["formation_error_rms_m"], v[b]["formation_error_rms_m"], "over the whole run"
        return ea, eb, la

    lines: list[str] = []
    if len(done) == len(names):
        lines.append(
            f"{_count(len(names))} completed"
            + (
                "."
                if len(names) > 1
                else f": RMS formation error {_fmt(err(names[0])[0])} m {err(names[0])[1]}"
                + (f" (t >= {settle:g} s)." if err(names[0])[1] == "after settling" else ".")
            )
        )
    else:
        lines.append(f"{len(done)} of {len(names)} variant(s) completed." if len(names) > 1 else "The run did not complete.")
        for n in names:
            if v[n]["exit_status"] != "completed":
                lines.append(f"- `{n}` {v[n]['exit_status']}: {v[n]['exit_reason']}. Its data up to that point is in `{n}.nc`.")
        if preset.faithful:
            lines.append("")
            lines.append("A faithful preset uses the printed numbers; when they do not do what the paper says, the run shows it.")
    lines.append("")
    covered = set()
    wf, nf = "with-feedforward", "without-feedforward"
    if wf in done and nf in done:
        covered.add((wf, nf))
        a, b, label = both(wf, nf)
        ratio = b / max(a, 1e-12)
        lines.append(
            f"With the estimated feedforward the RMS formation error {label} is {_fmt(a)} m, against {_fmt(b)} m "
            f"without it ({ratio:.3g}x): the paper's claim {'holds' if a < b else 'does NOT hold'} here."
        )
        lines.append("")
    pairs = []
    for i, a in enumerate(done):
        for b in done[i + 1 :]:
            if (a, b) in covered or a not in scenarios or b not in scenarios:
                continue
            diff = _differences(scenarios[a], scenarios[b])
            if len(diff) == 1:
                ((field, (xa, xb)),) = diff.items()
                ea, eb, label = both(a, b)
                pairs.append(
                    f"- `{a}` vs `{b}` (only `{field}` differs: {xa} vs {xb}): RMS formation error {label} "
                    f"{_fmt(ea)} m vs {_fmt(eb)} m (the second is {eb / max(ea, 1e-12):.3g}x the first)."
                )
    if pairs:
        lines.append("Variants that differ in one setting:")
        lines.append("")
        lines += pairs
        lines.append("")
    if len(done) >= 3:
        ranked = sorted(done, key=lambda n: both(n, n)[0] if math.isfinite(both(n, n)[0]) else math.inf)
        label = err(ranked[0])[1]
        lines.append("Ranked by RMS formation error " + label + ": " + ", ".join(f"`{n}` {_fmt(err(n)[0])} m" for n in ranked) + ".")
        lines.append("")
    for n in names:
        if error_growing(v[n]):
            lines.append(
                f"- `{n}` completed but its formation error is still growing: the RMS error of the last quarter of "
                f"the run is {_fmt(v[n].get('error_growth_ratio'))}x that of the quarter before (an unstable loop held back "
                "only by the tilt clamp or the run's length)."
            )
    while lines and not lines[-1]:
        lines.pop()
    return lines


def _report_md(preset: ReproductionPreset, metrics: dict[str, Any], figures: list[str], notes: list[str]) -> str:
    v = metrics["variants"]
    lines = [
        f"# Reproduction: `{preset.name}`",
        "",
        f"**{'Faithful' if preset.faithful else 'Ours (not in the paper)'}.** {preset.description}",
        "",
    ]
    if preset.figures_like:
        lines += [f"Compare with the paper's {preset.figures_like}.", ""]
    heads, rows = comparison_table(metrics)
    lines += ["## Comparison", ""]
    lines.append("| " + " | ".join(heads) + " |")
    lines.append("|---|" + "---|" * (len(heads) - 1))
    for r in rows:
        lines.append("| " + " | ".join(r) + " |")
    lines += ["", _comparison_caption(metrics), "", "## All numbers", ""]
    heads, rows = _table(metrics)
    lines.append("| " + " | ".join(heads) + " |")
    lines.append("|---|" + "---|" * (len(heads) - 1))
    for r in rows:
        lines.append("| " + " | ".join(r) + " |")
    lines.append("")
    settle = next(iter(v.values()))["settle_time_s"]
    lines.append(
        f"Formation error is the planar norm of eq. (28), X_i - r - d_i0; 'after settle' starts at t = {settle:.0f} s. "
        "Agent ids are 0-based (as in `metrics.json` and the scenario's `leaders`)."
    )
    lines.append("")
    # analysis
    lines.append("## Predicted by the linear analysis (`flatform analyze`)")
    lines.append("")
    any_an = False
    for name, m in v.items():
        an = m.get("analysis")
        if not an or "network" not in an:
            continue
        any_an = True
        net = an["network"]
        ag = an.get("agent_poles", {})
        hz = ag.get("x", {}).get("hurwitz") if isinstance(ag.get("x"), dict) else None
        lines.append(
            f"- **{name}**: agent X/Y chain Hurwitz: {hz}; whole-team loop "
            f"{'stable' if net.get('stable') else 'UNSTABLE'} (max Re = {_fmt(net.get('max_real_part'))} 1/s, "
            f"sampled spectral radius {_fmt(net.get('spectral_radius'), 6)})."
        )
        for w in an.get("warnings", [])[:4]:
            lines.append(f"  - {w}")
    if not any_an:
        lines.append("(analysis not available)")
    lines.append("")
    lines.append("## What the numbers mean")
    lines.append("")
    lines += notes
    lines.append("")
    lines.append("## Files")
    lines.append("")
    lines.append("- `report.html`: this report with every figure, on one self-contained page.")
    lines.append("- `metrics.json`: every number above, per variant and per agent; `*.nc`: the data (xarray/NetCDF).")
    for f in figures:
        lines.append(f"- `{f}`")
    lines.append("")
    lines.append("![XY paths](" + next((f for f in figures if f.startswith("xy_")), "") + ")")
    lines.append("")
    lines.append("![formation error](formation_error.png)")
    lines.append("")
    return "\n".join(lines)


def reproduce(name: str, out: str | os.PathLike, variants: Sequence[str] | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Run preset ``name`` (all its variants, or ``variants``) and write everything to ``out``.

    ``out`` is claimed (locked, checked) before the first simulation: a folder flatform may
    not replace is refused before any work (see :mod:`flatform._fileio`).

    Parameters
    ----------
    name : str
        A reproduction preset (``flatform reproduce --list``).
    out : path-like
        The output folder (replaced as a whole when everything is written).
    variants : sequence of str, optional
        Run only these variants (default: all of the preset's).
    progress : bool, optional
        Progress bar: None on a terminal only, False never, True always.

    Returns
    -------
    dict
        The content of ``metrics.json`` (see :func:`write_reproduction`).

    Raises
    ------
    flatform._fileio.OutputFolderError
        ``out`` may not or cannot be written.
    KeyboardInterrupt
        A run was interrupted (Ctrl-C): nothing is written.
    """
    from .. import __version__
    from ..sim.engine import simulate

    preset = get_reproduction(name)
    names = list(variants) if variants else list(preset.variants)
    results = []
    analyses = {}
    command = f"flatform reproduce {name}" + "".join(f" --variant {v}" for v in variants or [])
    with OutputClaim(out, command=command, version=__version__) as claim:
        for v in names:
            sc = preset.scenario(v)
            analyses[v] = analyze_safely(sc)
            res = simulate(sc, progress=progress)
            if str(res.status) == "interrupted":  # Ctrl-C inside the run: no partial output
                raise KeyboardInterrupt(res.reason)
            results.append((v, res))
        with claim.stage() as tmp:
            metrics = write_reproduction(tmp, preset, results, analyses)
    return metrics
