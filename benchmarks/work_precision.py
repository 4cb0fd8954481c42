"""Work-precision of the RK4 physics step: error of the formation metrics vs cost.

``python benchmarks/work_precision.py [PRESET] [--set FIELD=VALUE ...] [--out DIR] [--json]``

For one scenario (a preset name or a TOML file, with ``--set`` overrides, e.g.
``--set plant.motor_time_constant=0.03`` once the plant has motor dynamics), runs RK4 at the
physics steps ``T / n`` (T the control period; n = 1, 2, 4, 5, 8, 10, 20, 40, 80: 20 ms ..
0.25 ms at 50 Hz) and a reference run at ``--reference-ms`` (0.1 ms), and prints per step:

- the absolute error of ``formation_error_rms_after_settle_m``, ``formation_error_max_m`` and
  ``formation_error_max_after_settle_m`` against the reference run (m);
- the largest position difference from the reference run over the whole run (m), which bounds
  the change of any formation error sample (a difference of two positions: at most twice it);
- the cost: physics steps per simulated second (exact) and the kernel's wall time (best of
  ``--repeat`` calls; noisy on a shared machine: compare within one run only).

With ``--out DIR`` it writes ``work_precision.csv`` and ``work_precision.png`` (error vs physics
steps per second, log-log) there. Nothing is asserted; ``sim.dt_physics = "auto"``
(:mod:`flatform.sim.auto_step`) is checked against this study in ``tests/test_auto_step.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

METRICS = ("formation_error_rms_after_settle_m", "formation_error_max_m", "formation_error_max_after_settle_m")
DIVISORS = (1, 2, 4, 5, 8, 10, 20, 40, 80)


def parse_value(text: str):
    """A ``--set`` value as TOML (``1.5``, ``[1, 2]``, ``"x"``), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load(spec: str, sets: list[str]):
    """The scenario of a preset name or TOML file with the ``--set`` overrides applied."""
    from flatform.scenario import load_scenario

    sc = load_scenario(spec)
    ov = {}
    for item in sets:
        k, _, v = item.partition("=")
        ov[k.strip()] = parse_value(v.strip())
    return sc.with_overrides(ov) if ov else sc


def run_at(sc, dt: float, repeat: int = 1):
    """(result, best kernel wall time) of ``sc`` with ``sim.dt_physics = dt``."""
    from flatform import simulate

    s = sc.model_copy(update={"sim": sc.sim.model_copy(update={"dt_physics": dt, "record_estimates": False})})
    best = np.inf
    res = None
    for _ in range(repeat):
        res = simulate(s)
        best = min(best, float(res.dataset.attrs["wall_time_s"]))
    return res, best


def study(sc, reference_ms: float = 0.1, divisors=DIVISORS, repeat: int = 3) -> list[dict]:
    """The rows of the study (one per physics step, the reference run first).

    Parameters
    ----------
    sc : Scenario
        The scenario (its control period T sets the steps T / n).
    reference_ms : float
        The reference run's physics step, ms (T a whole multiple of it).
    divisors : sequence of int
        n of the steps T / n.
    repeat : int
        Timed calls per step (best kept).

    Returns
    -------
    list of dict
        ``dt_ms``, ``steps_per_s``, ``wall_s``, the metrics, their errors (``err_*``) and
        ``position_err_max_m``.
    """
    T = sc.sim.control_period
    ref, wall = run_at(sc, reference_ms * 1e-3, 1)
    mref = ref.metrics()
    pref = ref.dataset["states"].values[..., :3]
    rows = [{"dt_ms": reference_ms, "steps_per_s": 1e3 / reference_ms, "wall_s": wall, **{m: mref[m] for m in METRICS}, "reference": True}]
    for n in divisors:
        dt = T / n
        if dt < reference_ms * 1e-3 * (1 + 1e-9):
            continue
        res, wall = run_at(sc, dt, repeat)
        m = res.metrics()
        row = {"dt_ms": dt * 1e3, "steps_per_s": 1.0 / dt, "wall_s": wall, **{k: m[k] for k in METRICS}}
        for k in METRICS:
            row["err_" + k] = abs(m[k] - mref[k])
        if pref is not None:
            p = res.dataset["states"].values[..., :3]
            k_min = min(len(p), len(pref))
            row["position_err_max_m"] = float(np.nanmax(np.abs(p[:k_min] - pref[:k_min])))
        row["status"] = str(res.status)
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    head = "| dt (ms) | steps/s | kernel (s) | err RMS after settle (m) | err max (m) | err max after settle (m) | max position diff (m) |"
    lines = [head, "|" + "---|" * 7]
    for r in rows:
        if r.get("reference"):
            lines.append(
                f"| {r['dt_ms']:g} (reference) | {r['steps_per_s']:.0f} | {r['wall_s']:.3f} | {r[METRICS[0]]:.6g} | {r[METRICS[1]]:.6g} | {r[METRICS[2]]:.6g} | - |"
            )
            continue
        e = [r["err_" + k] for k in METRICS]
        lines.append(
            f"| {r['dt_ms']:g} | {r['steps_per_s']:.0f} | {r['wall_s']:.3f} | {e[0]:.2e} | {e[1]:.2e} | {e[2]:.2e} | {r.get('position_err_max_m', float('nan')):.2e} |"
        )
    return "\n".join(lines)


def figure(rows: list[dict], path: Path, title: str) -> None:
    """Error vs physics steps per simulated second (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [r for r in rows if not r.get("reference")]
    x = [r["steps_per_s"] for r in data]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for k, lab in zip(METRICS, ("RMS after settle", "max", "max after settle")):
        ax.loglog(x, [max(r["err_" + k], 1e-16) for r in data], "o-", label=f"formation error {lab}")
    ax.loglog(x, [max(r.get("position_err_max_m", np.nan), 1e-16) for r in data], "k.--", label="max position difference")
    ax.axhline(1e-4, color="grey", lw=0.8, ls=":", label="default tolerance 1e-4 m")
    for r in data:
        ax.annotate(f"{r['dt_ms']:g} ms", (r["steps_per_s"], max(r["err_" + METRICS[1]], 1e-16)), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("RK4 physics steps per simulated second (cost)")
    ax.set_ylabel("error vs RK4 at 0.1 ms (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-simulation-stable/with-feedforward", help="preset name or TOML file")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="scenario override (repeatable)")
    ap.add_argument("--reference-ms", type=float, default=0.1)
    ap.add_argument("--repeat", type=int, default=3, help="timed calls per step (best kept)")
    ap.add_argument("--out", type=Path, help="write work_precision.csv and .png here")
    ap.add_argument("--json", action="store_true", help="print the rows as one JSON line too")
    args = ap.parse_args(argv)
    sc = load(args.scenario, args.set)
    from flatform import simulate

    simulate(sc.model_copy(update={"sim": sc.sim.model_copy(update={"duration": sc.sim.control_period * 2})}))  # compile first
    t0 = time.perf_counter()
    rows = study(sc, args.reference_ms, repeat=args.repeat)
    print(
        f"scenario {args.scenario} {' '.join('--set ' + s for s in args.set)} ({sc.team.n_agents} agents, {sc.sim.duration:g} s, T = {sc.sim.control_period * 1e3:g} ms)"
    )
    print(table(rows))
    print(f"({time.perf_counter() - t0:.1f} s)")
    if args.out:
        import csv

        args.out.mkdir(parents=True, exist_ok=True)
        keys = sorted({k for r in rows for k in r})
        with open(args.out / "work_precision.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, keys)
            w.writeheader()
            w.writerows(rows)
        figure(rows, args.out / "work_precision.png", f"{args.scenario} {' '.join(args.set)}")
        print(f"wrote {args.out / 'work_precision.csv'} and {args.out / 'work_precision.png'}")
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
