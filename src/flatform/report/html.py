"""The run report: one self-contained HTML page (``report.html``).

The page needs no network and no other file: the figures are PNGs embedded as base64
``data:`` URIs, the style sheet is inline and there is no script. It shows

- the run's status (a diverged run says so, and where it stopped),
- the scenario (its TOML),
- the analysis summary (:func:`flatform.analysis.analyze` and ``format_summary``, or
  "analysis unavailable: <reason>"),
- the metrics table (team and per agent),
- the figures: XY paths with formation snapshots, formation error per agent, inter-distances
  and their errors, altitudes, tilt angles, thrust and torques with their limits, observer
  estimates vs truth.
"""

from __future__ import annotations

import base64
import html
import math
import os
from pathlib import Path
from typing import Any

from .._fileio import atomic_write_text
from ..results import Result
from ..scenario import Scenario

__all__ = ["analysis_summary", "render_html_report", "render_reproduction_html", "write_html_report", "write_index"]

_AUTO = object()

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0; color: #1d2430; background: #f6f7f9; }
main { max-width: 1100px; margin: 0 auto; padding: 1.2em 1.6em 3em; background: #fff; }
h1 { font-size: 1.5em; margin: 0.3em 0 0.2em; }
h2 { font-size: 1.15em; margin-top: 1.8em; border-bottom: 1px solid #dde1e6; padding-bottom: 0.2em; }
p.meta { color: #5a6472; margin: 0 0 1em; }
.status { padding: 0.7em 1em; border-radius: 6px; margin: 1em 0; font-weight: 600; }
.status.ok { background: #e6f4ea; color: #1e5e2f; border: 1px solid #b7dfc2; }
.status.bad { background: #fdecea; color: #8a1c12; border: 1px solid #f3b8b0; }
.warn { background: #fff7e0; border: 1px solid #f1d58a; padding: 0.5em 0.8em; border-radius: 6px; margin: 0.4em 0; font-size: 0.92em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #dde1e6; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f2f5; }
td.k, th.k { text-align: left; }
pre { background: #f4f5f7; border: 1px solid #e1e4e8; padding: 0.8em; overflow-x: auto; font-size: 0.82em; line-height: 1.35; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #e1e4e8; }
figcaption { color: #5a6472; font-size: 0.9em; margin-top: 0.3em; }
details summary { cursor: pointer; color: #2b5797; }
nav a { margin-right: 1em; color: #2b5797; text-decoration: none; }
"""


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{nd}g}"
    return html.escape(str(v))


def analysis_summary(scenario: Scenario, analysis: Any = _AUTO) -> tuple[str, bool]:
    """(summary text, available) from :mod:`flatform.analysis`; never raises.

    ``analysis`` is the result of ``analyze(scenario)`` if already computed (``None`` or a
    dict with an ``"error"`` key mean it failed), else it is computed here.

    Parameters
    ----------
    scenario : Scenario
        A valid scenario.
    analysis : optional
        ``analyze(scenario)`` if already computed.

    Returns
    -------
    (str, bool)
        The summary text (or why there is none) and whether an analysis was available.
    """
    import importlib

    try:
        an = importlib.import_module("..analysis", __package__)
    except Exception as exc:  # noqa: BLE001 - the module is optional
        return f"analysis unavailable: {type(exc).__name__}: {exc}", False
    if analysis is _AUTO or analysis is None:
        try:
            analysis = an.analyze(scenario).to_dict()
        except Exception as exc:  # noqa: BLE001 - a report never fails on the analysis
            return f"analysis unavailable: {type(exc).__name__}: {exc}", False
    if isinstance(analysis, dict) and set(analysis) == {"error"}:
        return f"analysis unavailable: {analysis['error']}", False
    try:
        return str(an.format_summary(analysis)), True
    except Exception as exc:  # noqa: BLE001
        from .._jsonutil import dumps

        try:
            return f"(format_summary failed: {type(exc).__name__}: {exc})\n{dumps(analysis)}", True
        except Exception:  # noqa: BLE001
            return f"analysis unavailable: {type(exc).__name__}: {exc}", False


def _figures(results: list[tuple[str, Result]], prefix: str, out: Path | None) -> list[Any]:
    """The report's figures, drawn from the data (never read back from ``out``), written to ``out``."""
    from . import plots

    return plots.draw_figures(results, prefix=prefix, out=out)


def _figure_html(fig: Any) -> str:
    """One ``<figure>`` with the PNG inlined, or a warning line if it could not be drawn."""
    if not fig.png:
        return f'<p class="warn">{html.escape(fig.title)}: {html.escape(fig.caption)}</p>'
    b64 = base64.b64encode(fig.png).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(fig.title)}" src="data:image/png;base64,{b64}">'
        f"<figcaption><b>{html.escape(fig.title)}.</b> {html.escape(fig.caption)}</figcaption></figure>"
    )


def _metrics_tables(m: dict[str, Any]) -> str:
    rows = [
        ("exit status", m.get("exit_status"), ""),
        ("end time", m.get("t_end_s"), "s"),
        ("formation error RMS", m.get("formation_error_rms_m"), "m"),
        ("formation error max", m.get("formation_error_max_m"), "m"),
        (f"formation error RMS after {m.get('settle_time_s', 0):g} s", m.get("formation_error_rms_after_settle_m"), "m"),
        (f"formation error max after {m.get('settle_time_s', 0):g} s", m.get("formation_error_max_after_settle_m"), "m"),
        ("inter-distance error RMS", m.get("inter_distance_error_rms_m"), "m"),
        ("inter-distance error max", m.get("inter_distance_error_max_m"), "m"),
        ("altitude error RMS", m.get("altitude_error_rms_m"), "m"),
        ("altitude error max", m.get("altitude_error_max_m"), "m"),
        ("lag behind the reference", m.get("lag_s"), "s"),
        ("max tilt", m.get("max_tilt_deg"), "deg"),
        ("samples at an actuator limit", m.get("saturation_fraction"), "fraction"),
    ]
    if "rotor_saturation_fraction" in m:  # the rotor plant (issue 14)
        rows.append(("control periods with a clipped rotor command (mean over agents)", m["rotor_saturation_fraction"], "fraction"))
    out = ['<table><tr><th class="k">metric</th><th>value</th><th class="k">unit</th></tr>']
    for k, v, u in rows:
        out.append(f'<tr><td class="k">{html.escape(k)}</td><td>{_fmt(v)}</td><td class="k">{u}</td></tr>')
    out.append("</table>")
    per = m.get("per_agent") or {}
    if per:
        cols = [
            ("RMS err [m]", "formation_error_rms_m"),
            ("max err [m]", "formation_error_max_m"),
            ("RMS err after settle [m]", "formation_error_rms_after_settle_m"),
            ("altitude RMS [m]", "altitude_error_rms_m"),
            ("max tilt [deg]", "max_tilt_deg"),
            ("lag [s]", "lag_s"),
        ]
        out.append(
            "<details open><summary>per agent (ids 0-based, as in metrics.json and the scenario's leaders)</summary>"
            "<table><tr><th>agent</th>" + "".join(f"<th>{c}</th>" for c, _ in cols) + "</tr>"
        )
        for i, a in per.items():
            out.append(f"<tr><td>{int(i)}</td>" + "".join(f"<td>{_fmt(a.get(k))}</td>" for _, k in cols) + "</tr>")
        out.append("</table></details>")
    edges = m.get("inter_distance") or {}
    if edges:
        out.append(
            "<details><summary>per edge i-j (agent ids 0-based)</summary>"
            "<table><tr><th>edge</th><th>desired [m]</th><th>RMS err [m]</th><th>max err [m]</th></tr>"
        )
        for e, d in list(edges.items())[:200]:
            i, j = (int(x) for x in e.split("-"))
            out.append(f"<tr><td>{i}-{j}</td><td>{_fmt(d.get('desired_m'))}</td><td>{_fmt(d.get('rms_m'))}</td><td>{_fmt(d.get('max_m'))}</td></tr>")
        out.append("</table></details>")
    out.extend(_faults_html(m))
    return "\n".join(out)


def _faults_html(m: dict[str, Any]) -> list[str]:
    """Events (with their times) and message counts of a run with a ``faults`` section (issue 14)."""
    if "events" not in m:
        return []
    out = ["<h3>Fault events</h3>"]
    if m["events"]:
        out.append("<table><tr><th>t [s]</th><th>event</th><th>agents (0-based)</th></tr>")
        for e in m["events"]:
            kind = e["kind"] + (f" ({e['mode']})" if "mode" in e else "")
            what = {"leaderless": "lost their leader", "leader-regained": "have a leader again"}.get(e["kind"], "")
            out.append(f"<tr><td>{_fmt(e['t'])}</td><td>{html.escape(kind)}</td><td>{html.escape(', '.join(map(str, e['agents'])))} {what}</td></tr>")
        out.append("</table>")
    else:
        out.append("<p>none</p>")
    msg = m.get("messages") or {}
    if "sent" in msg:
        out.append(f"<p>messages: {msg['sent']} sent, {msg['lost']} lost, {msg['late']} late (delivered with jitter).</p>")
    return out


def _analysis_of(sc: Scenario, analysis: Any) -> Any:
    if analysis is _AUTO:
        try:
            from ..analysis import analyze

            return analyze(sc).to_dict()
        except Exception as exc:  # noqa: BLE001 - a report never fails on the analysis
            return {"error": f"{type(exc).__name__}: {exc}"}
    return analysis


def _status_html(sc: Scenario, res: Result, m: dict[str, Any], variant: str) -> str:
    if res.completed:
        return f'<div class="status ok">Completed: {m["t_end_s"]:.3f} s simulated.</div>'
    return (
        f'<div class="status bad">This run {html.escape(res.status)}: {html.escape(res.reason)}. '
        f"It stopped at t = {m['t_end_s']:.3f} s of {sc.sim.duration:g} s; the data up to that point is kept "
        f"(<code>{html.escape(variant)}.nc</code>) and shown below.</div>"
    )


def _facts(sc: Scenario, res: Result) -> str:
    ds = res.dataset
    leaders = ", ".join(str(i) for i in sc.leaders)
    return (
        f"{sc.team.n_agents} agents ({html.escape(sc.team.vehicle.preset if sc.team.vehicles is None else 'per-agent vehicles')}, "
        f"ids 0..{sc.team.n_agents - 1}), graph {html.escape(sc.graph.kind)} with {len(res.edges())} edges, "
        f"leader(s) {leaders}; formation {html.escape(sc.formation.shape)}; "
        f"reference {html.escape(sc.reference.kind)}; law {html.escape(sc.controller.law)}; feedforward {html.escape(sc.feedforward.mode)}; "
        f"{sc.sim.duration:g} s at {1 / sc.sim.control_period:g} Hz, backend {html.escape(str(ds.attrs.get('backend', '')))}, "
        f"wall time {float(ds.attrs.get('wall_time_s', math.nan)):.2f} s"
    )


def _head(title: str) -> list[str]:
    return [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_CSS}</style></head><body><main>",
    ]


def _warnings_html(analysis: Any) -> list[str]:
    lint = list(analysis.get("warnings", [])) if isinstance(analysis, dict) else []
    return [f'<div class="warn">warning: {html.escape(w)}</div>' for w in lint]


def _analysis_html(sc: Scenario, analysis: Any) -> str:
    summary, have = analysis_summary(sc, analysis)
    return f"<pre>{html.escape(summary)}</pre>" if have else f'<p class="warn">{html.escape(summary)}</p>'


def render_html_report(scenario: Scenario, result: Result, analysis: Any = _AUTO, *, variant: str = "run", out: str | os.PathLike | None = None) -> str:
    """The report page of one run as a string (see :func:`write_html_report`).

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    result : Result
        A single run.
    analysis : optional
        As for :func:`write_html_report`.
    variant : str
        Name of the run's data file and figure suffix.
    out : path-like, optional
        A folder to write the figures into as PNG files; None: drawn in memory only.
        Figures are always drawn from ``result``, never read back from files.

    Returns
    -------
    str
        The whole HTML page (self-contained: figures inlined as base64 PNG).
    """
    from .. import __version__
    from ..scenario import scenario_to_toml

    sc = scenario
    res = result
    m = res.metrics()
    analysis = _analysis_of(sc, analysis)
    figs = _figures([(variant, res)], f"{sc.name} / ", Path(out) if out is not None else None)
    parts = _head(f"flatform report: {sc.name}") + [
        f"<h1>flatform report: {html.escape(sc.name)}</h1>",
        f'<p class="meta">{html.escape(sc.description) if sc.description else ""}</p>',
        f'<p class="meta">{_facts(sc, res)}. flatform {html.escape(__version__)}, seed {sc.sim.seed}.</p>',
        '<nav><a href="#analysis">analysis</a><a href="#metrics">metrics</a><a href="#figures">figures</a><a href="#scenario">scenario</a></nav>',
        _status_html(sc, res, m, variant),
        *_warnings_html(analysis),
        '<h2 id="analysis">Analysis (linearized stability)</h2>',
        _analysis_html(sc, analysis),
        '<h2 id="metrics">Metrics</h2>',
        _metrics_tables(m),
        '<h2 id="figures">Figures</h2>',
        *(_figure_html(f) for f in figs),
        '<h2 id="scenario">Scenario</h2>',
        "<p>Run it again with <code>flatform run scenario.toml --out DIR</code> "
        "(this TOML is also saved as <code>scenario.toml</code> by <code>flatform run</code>).</p>",
        f"<pre>{html.escape(scenario_to_toml(sc))}</pre>",
        "</main></body></html>",
    ]
    return "\n".join(parts) + "\n"


def write_html_report(out: str | os.PathLike, scenario: Scenario, result: Result, analysis: Any = _AUTO, *, variant: str = "run") -> Path:
    """Write ``out/report.html`` (atomically) and the figures it shows as PNG files.

    Every figure is drawn again from ``result`` and replaces the PNG of the same name in
    ``out`` (so ``flatform report DIR`` never shows a stale figure).

    Parameters
    ----------
    out : path
        An existing folder (``flatform run`` passes its staging folder).
    scenario : Scenario
    result : Result
        A single run (not a batch).
    analysis : optional
        ``flatform.analysis.analyze(scenario)`` if already computed; ``None`` or
        ``{"error": ...}`` if it failed (then it is tried again here).
    variant : str
        Name of the run's data file (``variant.nc``) and figure suffix.

    Returns
    -------
    Path
        The ``report.html`` written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.html"
    atomic_write_text(path, render_html_report(scenario, result, analysis, variant=variant, out=out))
    return path


def _inline_md(text: str) -> str:
    """A line of the reports' Markdown (``code``, **bold**) as HTML."""
    import re

    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)


def _notes_html(lines: list[str]) -> list[str]:
    out, items = [], []
    for ln in [*lines, ""]:
        if ln.startswith(("- ", "  - ")):
            items.append(f"<li>{_inline_md(ln.lstrip()[2:])}</li>")
            continue
        if items:
            out.append("<ul>" + "".join(items) + "</ul>")
            items = []
        if ln.strip():
            out.append(f"<p>{_inline_md(ln)}</p>")
    return out


def _table_html(heads: list[str], rows: list[list[str]], caption: str, anchor: str, title: str) -> list[str]:
    """A titled table with its caption: HTML lines (the first column is the key column)."""
    return [
        f'<h2 id="{anchor}">{html.escape(title)}</h2>',
        "<table><tr>" + "".join(f"<th{_K if k == 0 else ''}>{html.escape(h)}</th>" for k, h in enumerate(heads)) + "</tr>",
        *("<tr>" + "".join(f"<td{_K if k == 0 else ''}>{html.escape(c)}</td>" for k, c in enumerate(r)) + "</tr>" for r in rows),
        "</table>",
        f'<p class="meta">{html.escape(caption)}</p>',
    ]


def render_reproduction_html(
    name: str,
    description: str,
    faithful: bool,
    figures_like: str,
    runs: list[tuple[str, Scenario, Result, Any]],
    table: tuple[list[str], list[list[str]]],
    notes: list[str],
    figures: list[Any],
    comparison: tuple[list[str], list[list[str]], str] | None = None,
) -> str:
    """The page of a reproduction: every variant of a preset on one self-contained page.

    Parameters
    ----------
    name, description : str
        The preset's name and description.
    faithful : bool
        Whether the preset uses the paper's printed numbers.
    figures_like : str
        The paper's figures it compares with (empty: none).
    runs : list of (str, Scenario, Result, analysis)
        Every variant: its name, scenario, result and ``analyze`` output (or ``None`` /
        ``{"error": ...}``).
    table : (list of str, list of list of str)
        The summary table: column headers (the first is the variant) and one row of
        formatted cells per variant.
    notes : list of str
        "What the numbers mean", one Markdown line each (``- `` starts a list item).
    figures : list of DrawnFigure
        :func:`flatform.report.plots.draw_figures` of the runs.
    comparison : (list of str, list of list of str, str), optional
        The comparison table (:func:`flatform.report.reproduce.comparison_table`: headers,
        rows, the caption saying what the columns mean), shown before the summary.

    Returns
    -------
    str
        The whole HTML page (figures inlined as base64 PNG; no script, no external file).
    """
    from .. import __version__
    from ..scenario import scenario_to_toml

    def vid(v: str) -> str:
        return "v-" + "".join(c if c.isalnum() else "-" for c in v)

    heads, rows = table
    shared = [f for f in figures if f.variant is None]
    parts = _head(f"flatform reproduction: {name}") + [
        f"<h1>flatform reproduction: {html.escape(name)}</h1>",
        f'<p class="meta"><b>{"Faithful" if faithful else "Ours (not in the paper)"}.</b> {html.escape(description)}</p>',
        f'<p class="meta">{len(runs)} variant(s); agent ids are 0-based (as in metrics.json and the scenarios\' leaders). '
        f"flatform {html.escape(__version__)}." + (f" Compare with the paper's {html.escape(figures_like)}." if figures_like else "") + "</p>",
        "<nav>"
        + ('<a href="#comparison">comparison</a>' if comparison else "")
        + '<a href="#summary">summary</a><a href="#meaning">what the numbers mean</a><a href="#figures">figures</a>'
        + "".join(f'<a href="#{vid(v)}">{html.escape(v)}</a>' for v, *_ in runs)
        + "</nav>",
        *(_table_html(*comparison, "comparison", "Comparison") if comparison else []),
        '<h2 id="summary">Summary</h2>',
        "<table><tr>" + "".join(f"<th{_K if k == 0 else ''}>{html.escape(h)}</th>" for k, h in enumerate(heads)) + "</tr>",
        *("<tr>" + "".join(f"<td{_K if k == 0 else ''}>{html.escape(c)}</td>" for k, c in enumerate(r)) + "</tr>" for r in rows),
        "</table>",
        '<h2 id="meaning">What the numbers mean</h2>',
        *_notes_html(notes),
        '<h2 id="figures">Figures over every variant</h2>',
        *(_figure_html(f) for f in shared),
    ]
    for v, sc, res, analysis in runs:
        m = res.metrics()
        parts += [
            f'<h2 id="{vid(v)}">Variant {html.escape(v)}</h2>',
            f'<p class="meta">{_facts(sc, res)}; data <code>{html.escape(v)}.nc</code>.</p>',
            _status_html(sc, res, m, v),
            *_warnings_html(analysis),
            "<h3>Analysis (linearized stability)</h3>",
            _analysis_html(sc, analysis),
            "<h3>Metrics</h3>",
            _metrics_tables(m),
            "<h3>Figures</h3>",
            *(_figure_html(f) for f in figures if f.variant == v),
            f"<details><summary>scenario of {html.escape(v)} (TOML)</summary><pre>{html.escape(scenario_to_toml(sc))}</pre></details>",
        ]
    parts.append("</main></body></html>")
    return "\n".join(parts) + "\n"


_K = ' class="k"'
_INDEX_MARK = '<meta name="generator" content="flatform index">'


def write_index(out_dir: str | os.PathLike, names: list[str]) -> Path:
    """Write ``out_dir/index.html``: one page over the presets of ``flatform demo``.

    Each preset written in ``out_dir/NAME/`` gets a row per variant with its status and
    errors (from ``NAME/metrics.json``) and links to ``NAME/report.html`` and
    ``NAME/report.md``; a preset without ``metrics.json`` is listed as "not written" (so
    calling it before the first run both checks the folder and lists what is to come).
    ``out_dir`` is created if needed; an ``index.html`` flatform did not write is never
    replaced.

    Parameters
    ----------
    out_dir : path-like
        The folder holding one output folder per preset (``flatform demo --out``).
    names : list of str
        The presets, in the order to list them.

    Returns
    -------
    Path
        The ``index.html`` written.

    Raises
    ------
    flatform._fileio.OutputFolderError
        ``out_dir/index.html`` exists and was not written by flatform.
    """
    import json

    from .. import __version__
    from .._fileio import OutputFolderError

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "index.html"
    if path.exists() and _INDEX_MARK not in path.read_text(encoding="utf-8", errors="replace"):
        raise OutputFolderError(f"{str(path)!r} exists and was not written by flatform; move it away or choose another --out")
    q = html.escape
    parts = _head("flatform demo: every preset")
    parts.insert(2, _INDEX_MARK)
    parts += [
        "<h1>flatform demo</h1>",
        f'<p class="meta">One folder per preset, each with its self-contained <code>report.html</code>, '
        f"<code>report.md</code>, <code>metrics.json</code>, figures and data. Errors are planar formation errors of "
        f"eq. (28); agent ids are 0-based. flatform {q(__version__)}.</p>",
        '<table><tr><th class="k">preset</th><th class="k">variant</th><th class="k">exit</th><th>RMS err [m]</th>'
        '<th>RMS err after settle [m]</th><th>max tilt [deg]</th><th class="k">report</th></tr>',
    ]
    for name in names:
        mp = out_dir / name / "metrics.json"
        try:
            data = json.loads(mp.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            parts.append(f'<tr><td class="k">{q(name)}</td><td class="k" colspan="6">not written (no {q(name)}/metrics.json)</td></tr>')
            continue
        variants = data.get("variants", {})
        link = f'<a href="{q(name)}/report.html">report.html</a> · <a href="{q(name)}/report.md">report.md</a>'
        for k, (v, m) in enumerate(variants.items()):
            first = f'<td class="k" rowspan="{len(variants)}"><b>{q(name)}</b>{" (faithful)" if data.get("faithful") else ""}</td>' if k == 0 else ""
            last = f'<td class="k" rowspan="{len(variants)}">{link}</td>' if k == 0 else ""
            parts.append(
                f'<tr>{first}<td class="k">{q(v)}</td><td class="k">{q(str(m.get("exit_status")))}</td>'
                f"<td>{_fmt(m.get('formation_error_rms_m'))}</td><td>{_fmt(m.get('formation_error_rms_after_settle_m'))}</td>"
                f"<td>{_fmt(m.get('max_tilt_deg'))}</td>{last}</tr>"
            )
        if data.get("description"):
            parts.append(f'<tr><td></td><td class="k meta" colspan="6">{q(data["description"])}</td></tr>')
    parts += ["</table>", "</main></body></html>"]
    atomic_write_text(path, "\n".join(parts) + "\n")
    return path
