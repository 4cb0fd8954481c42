"""``flatform sweep-report STORE``: the metrics table, figures and report.html of a sweep store.

Figures: the headline metric (RMS formation error after settling, else over the whole run)
against each swept field, mean over the seeds with their spread (min to max) as error bars,
one line per combination of the other fields; and, with two numeric fields, a 2-D map of
the metric (median over seeds and the other fields) with the linear analysis' prediction
drawn on top: the analysed stability boundary (spectral radius 1 of the sampled team loop)
and a cross on every configuration the analysis predicts unstable. An analysis store
(``--analyze``) maps the spectral radius itself.
"""

from __future__ import annotations

import html
import json
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["sweep_report", "headline_metric", "point_table"]

#: rows of the HTML table at most (the store holds them all)
MAX_TABLE_ROWS = 300


def headline_metric(ds: Any) -> str:
    """The metric the figures show: after settling when any run has it, else over the whole run.

    Parameters
    ----------
    ds : xarray.Dataset
        An opened sweep store.

    Returns
    -------
    str
        A variable name of ``ds``.
    """
    if ds.attrs.get("kind") == "analysis":
        return "spectral_radius"
    for name in ("formation_error_rms_after_settle_m", "formation_error_rms_m"):
        if name in ds and np.isfinite(ds[name].values.astype(float)).any():
            return name
    return "formation_error_rms_m"


def point_table(ds: Any, fields: list[str], metric: str) -> list[dict[str, Any]]:
    """One row per swept point (the seeds pooled): the fields, runs, completed runs, metric stats.

    Parameters
    ----------
    ds : xarray.Dataset
        An opened, loaded sweep store.
    fields : list of str
        The swept fields.
    metric : str
        The metric summarised.

    Returns
    -------
    list of dict
        Keys: each field, ``runs``, ``completed``, ``mean``, ``std``, ``min``, ``max`` (NaN-aware).
    """
    done = ds["done"].values != 0
    vals = ds[metric].values.astype(float) if metric in ds else np.full(ds.sizes["run"], np.nan)
    status = _strs(ds["exit_status"].values) if "exit_status" in ds else np.full(ds.sizes["run"], "", dtype=object)
    cols = [ds[f].values.tolist() if _numeric(ds, f) else _strs(ds[f].values).tolist() for f in fields]
    keys = [tuple(c[i] for c in cols) for i in range(ds.sizes["run"])]
    rows: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        if done[i]:
            rows.setdefault(k, []).append(i)
    out = []
    for k, idx in rows.items():
        v = vals[idx]
        fin = v[np.isfinite(v)]
        row = dict(zip(fields, k))
        row.update(
            runs=len(idx),
            completed=int(np.sum(status[idx] == "completed")),
            mean=float(fin.mean()) if fin.size else float("nan"),
            std=float(fin.std()) if fin.size else float("nan"),
            min=float(fin.min()) if fin.size else float("nan"),
            max=float(fin.max()) if fin.size else float("nan"),
        )
        out.append(row)
    return out


def _strs(a: Any) -> np.ndarray:
    """Any string array (numpy's StringDType included) as plain ``str`` values."""
    return np.array([str(v) for v in np.asarray(a).tolist()], dtype=object)


def _numeric(ds: Any, f: str) -> bool:
    return np.issubdtype(ds[f].dtype, np.number)


def _metric_vs_field(ds: Any, fields: list[str], f: str, metric: str, rows: list[dict[str, Any]]) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    others = [g for g in fields if g != f]
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[g] for g in others), []).append(r)
    for n, (k, rs) in enumerate(sorted(groups.items(), key=lambda kv: str(kv[0]))):
        rs = sorted(rs, key=lambda r: r[f])
        x = [r[f] for r in rs]
        m = np.array([r["mean"] for r in rs])
        lo, hi = m - np.array([r["min"] for r in rs]), np.array([r["max"] for r in rs]) - m
        label = ", ".join(f"{g} = {v:g}" if isinstance(v, float) else f"{g} = {v}" for g, v in zip(others, k)) if n < 8 else None
        ax.errorbar(x, m, yerr=[lo, hi], marker="o", ms=3, capsize=3, lw=1, color=None if n < 8 else "0.7", label=label)
    ax.set_xlabel(f)
    ax.set_ylabel(metric)
    pos = np.array([r["mean"] for r in rows])
    if np.all(pos[np.isfinite(pos)] > 0) and np.isfinite(pos).any() and np.nanmax(pos) / max(np.nanmin(pos), 1e-300) > 30:
        ax.set_yscale("log")
    ax.set_title(f"{metric} vs {f}: mean over seeds, bars min..max")
    if others and len(groups) > 1:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _rebuild_spec(ds: Any) -> Any:
    from ..scenario import scenario_from_toml
    from .spec import parse_spec

    base = scenario_from_toml(ds.attrs["base_scenario"], source="the store's base scenario")
    return parse_spec(tomllib.loads(ds.attrs["spec"]), scenario=base, text=ds.attrs["spec"])


def _value(v: Any) -> Any:
    """A stored coordinate value as the scenario field takes it (lists and tables were stored as JSON)."""
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    try:
        return json.loads(str(v))
    except ValueError:
        return str(v)


def _analysis_grid(ds: Any, fields: list[str], xs: np.ndarray, ys: np.ndarray) -> np.ndarray | None:
    """Spectral radius of the sampled team loop on the (xs, ys) grid, the other fields at their first value."""
    from .analysis import analysis_row

    try:
        spec = _rebuild_spec(ds)
    except Exception:  # noqa: BLE001 - a store of another version: no prediction drawn
        return None
    first = {g: _value(ds[g].values[0]) for g in fields[2:]}
    out = np.full((len(ys), len(xs)), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            try:
                sc = spec.scenario.with_overrides({fields[0]: float(x), fields[1]: float(y), **first})
            except Exception:  # noqa: BLE001 - an invalid combination has no prediction
                continue
            out[j, i] = analysis_row(sc)["spectral_radius"]
    return out


def _map(ds: Any, fields: list[str], metric: str) -> Any:
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    f0, f1 = fields[0], fields[1]
    done = ds["done"].values != 0
    x, y = ds[f0].values[done].astype(float), ds[f1].values[done].astype(float)
    v = ds[metric].values[done].astype(float)
    xs, ys = np.unique(x), np.unique(y)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, yy in enumerate(ys):
        for i, xx in enumerate(xs):
            sel = v[(x == xx) & (y == yy)]
            sel = sel[np.isfinite(sel)]
            if sel.size:
                grid[j, i] = np.median(sel)
    fin = grid[np.isfinite(grid)]
    norm = LogNorm(vmin=fin.min(), vmax=fin.max()) if fin.size and fin.min() > 0 and fin.max() > fin.min() else None
    regular = len(xs) * len(ys) <= 4 * max(len(x), 1) and len(xs) > 1 and len(ys) > 1
    if regular:
        im = ax.pcolormesh(xs, ys, np.ma.masked_invalid(grid), shading="nearest", norm=norm, cmap="viridis")
    else:
        im = ax.scatter(x, y, c=v, norm=norm, cmap="viridis", s=18)
    fig.colorbar(im, ax=ax, label=f"{metric} (median over seeds)")
    if "exit_status" in ds:
        bad = _strs(ds["exit_status"].values[done]) != "completed"
        if bad.any():
            ax.scatter(x[bad], y[bad], marker="s", facecolors="none", edgecolors="red", s=60, label="a run diverged")
    rho = grid if ds.attrs.get("kind") == "analysis" else (_analysis_grid(ds, fields, xs, ys) if regular else None)
    if rho is not None and np.isfinite(rho).any():
        if len(xs) > 1 and len(ys) > 1 and np.nanmin(rho) < 1 < np.nanmax(rho):
            ax.contour(xs, ys, rho, levels=[1.0], colors="white", linewidths=2)
            ax.plot([], [], color="white", lw=2, label="analysis: stability boundary")
        XX, YY = np.meshgrid(xs, ys)
        un = rho >= 1
        if un.any():
            ax.scatter(XX[un], YY[un], marker="x", color="white", s=40, label="analysis: unstable")
    ax.set_xlabel(f0)
    ax.set_ylabel(f1)
    ax.set_title(f"{metric} over {f0} x {f1}")
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=7, facecolor="0.85")
    fig.tight_layout()
    return fig


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not np.isfinite(v) else f"{v:.4g}"
    return html.escape(str(v))


def sweep_report(store: str | os.PathLike, out: str | os.PathLike | None = None, command: str = "flatform sweep-report") -> Path:
    """Write the metrics table, the figures and report.html of a sweep store.

    Parameters
    ----------
    store : path-like
        A store of ``flatform sweep`` (or ``--analyze``).
    out : path-like, optional
        The output folder (default: ``STORE-report`` beside the store, ``.zarr`` dropped);
        replaced only under the rules of :mod:`flatform._fileio`.
    command : str, optional
        Recorded in the folder's marker.

    Returns
    -------
    Path
        The report.html written.
    """
    import xarray as xr

    from .. import __version__
    from .._fileio import OutputClaim, atomic_write_text
    from ..report.plots import save_figure
    from .store import read_attrs

    read_attrs(store)
    ds = xr.open_zarr(store).load()
    fields = json.loads(ds.attrs.get("fields", "[]"))
    metric = headline_metric(ds)
    rows = point_table(ds, fields, metric)
    name = Path(store).name.removesuffix(".zarr")
    dest = Path(out) if out is not None else Path(store).resolve().parent / f"{name}-report"
    n_done = int((ds["done"].values != 0).sum())
    with OutputClaim(dest, command=command, version=__version__) as claim:
        with claim.stage() as tmp:
            figs: list[tuple[str, str]] = []
            for f in fields:
                if _numeric(ds, f) and rows:
                    fn = f"metric_vs_{f.replace('.', '_').replace('[', '_').replace(']', '')}.png"
                    save_figure(_metric_vs_field(ds, fields, f, metric, rows), tmp / fn)
                    figs.append((fn, f"{metric} against {f}"))
            if len(fields) >= 2 and _numeric(ds, fields[0]) and _numeric(ds, fields[1]) and n_done:
                save_figure(_map(ds, fields, metric), tmp / "map.png")
                figs.append(("map.png", f"{metric} over {fields[0]} x {fields[1]}, with the linear analysis' prediction"))
            table = [["<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in [*fields, "runs", "completed", f"mean {metric}", "std", "min", "max"]) + "</tr>"]]
            for r in rows[:MAX_TABLE_ROWS]:
                cells = [r[f] for f in fields] + [r["runs"], r["completed"], r["mean"], r["std"], r["min"], r["max"]]
                table.append(["<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in cells) + "</tr>"])
            kind = ds.attrs.get("kind", "simulation")
            page = [
                '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
                f"<title>sweep {html.escape(name)}</title>",
                "<style>body{font-family:sans-serif;max-width:60em;margin:auto}table{border-collapse:collapse}"
                "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}img{max-width:100%}</style></head><body>",
                f"<h1>Sweep {html.escape(name)}</h1>",
                f"<p>{kind} sweep over {', '.join(html.escape(f) for f in fields) or 'no axes'}: {n_done} of {ds.sizes['run']} runs stored"
                + (f", {ds.attrs.get('n_excluded')} left out by the constraints" if ds.attrs.get("n_excluded") else "")
                + ". Open the data with <code>xarray.open_zarr(STORE)</code>.</p>",
                "<h2>Spec</h2><pre>" + html.escape(ds.attrs.get("spec", "")) + "</pre>",
                f"<h2>Metrics per point</h2><table>{''.join(c for row in table for c in row)}</table>",
            ]
            if len(rows) > MAX_TABLE_ROWS:
                page.append(f"<p>{len(rows) - MAX_TABLE_ROWS} more points are in the store.</p>")
            for fn, cap in figs:
                page.append(f'<figure><img src="{fn}" alt="{html.escape(cap)}"><figcaption>{html.escape(cap)}</figcaption></figure>')
            page.append("</body></html>")
            atomic_write_text(tmp / "report.html", "\n".join(page))
            atomic_write_text(tmp / "metrics_table.json", json.dumps(rows, indent=1, default=str))
    return dest / "report.html"
