"""Command line: ``flatform reproduce|run|analyze|presets|demo``.

Exit status: 0 success (a run that diverged still succeeds: its status is in the outputs),
2 invalid input (the message names the field), 1 an unexpected internal error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from .errors import FlatformError

__all__ = ["main"]


def _parse_value(text: str) -> Any:
    """A --set value: TOML/JSON literal if it parses (numbers, booleans, lists, inf), else a string."""
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _overrides(items: Sequence[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise FlatformError(f"--set {item!r}: expected FIELD=VALUE, e.g. --set controller.gains.bandwidth=2.0")
        k, v = item.split("=", 1)
        out[k.strip()] = _parse_value(v.strip())
    return out


def _load(spec: str, sets: Sequence[str] | None):
    from .scenario_io import load_scenario

    sc = load_scenario(spec)
    ov = _overrides(sets)
    return sc.with_overrides(ov) if ov else sc


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .presets import reproduction_presets
    from .reproduce import reproduce

    if args.list:
        for name, p in reproduction_presets().items():
            print(f"{name}{'  (faithful)' if p.faithful else ''}")
        return 0
    if not args.name:
        raise FlatformError("reproduce needs a preset NAME (see `flatform reproduce --list`)")
    out = Path(args.out or f"out/{args.name}")
    metrics = reproduce(args.name, out, variants=args.variant, progress=None)
    print(f"{args.name}: wrote {out}/ (metrics.json, report.md, figures, data)")
    for v, m in metrics["variants"].items():
        print(f"  {v:24s} {m['exit_status']:10s} RMS formation error {m['formation_error_rms_m']:.4g} m, after settling {m['formation_error_rms_after_settle_m']:.4g} m")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    out = Path(args.out)
    for name in args.presets:
        metrics = reproduce(name, out / name, progress=None)
        print(f"{name}: wrote {out / name}/")
        for v, m in metrics["variants"].items():
            print(f"  {v:24s} {m['exit_status']:10s} RMS formation error after settling {m['formation_error_rms_after_settle_m']:.4g} m")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from .presets import ReproductionPreset
    from .reproduce import staged_output, write_reproduction
    from .sim.engine import simulate

    sc = _load(args.scenario, args.set)
    if args.backend:
        sc = sc.with_overrides({"sim.backend": args.backend})
    res = simulate(sc, progress=None)
    preset = ReproductionPreset(sc.name, sc.description, sc.faithful, sc, {"run": {}})
    analyses = {}
    try:
        from .analysis import analyze

        analyses["run"] = analyze(sc)
    except Exception:  # noqa: BLE001 - a report never fails on the analysis
        analyses["run"] = None
    out = Path(args.out)
    with staged_output(out) as tmp:
        write_reproduction(tmp, preset, [("run", res)], analyses)
        try:
            from .report import write_html_report

            write_html_report(tmp, sc, res, analyses["run"])
        except ImportError:
            pass
    m = res.metrics()
    print(f"{sc.name}: {res.status} {res.reason}; RMS formation error {m['formation_error_rms_m']:.4g} m; wrote {out}/")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze, format_summary

    sc = _load(args.scenario, args.set)
    res = analyze(sc)
    if args.json:
        from .reproduce import _dumps

        print(_dumps(res).replace("\n", " ") if args.compact else _dumps(res))
    else:
        print(format_summary(res))
    return 0


def cmd_presets(args: argparse.Namespace) -> int:
    from .presets import scenario_presets

    for name, sc in scenario_presets().items():
        print(f"{name:45s} {'faithful' if sc.faithful else 'ours':9s} {sc.description[:80]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flatform", description="Flatness-based formation tracking of quadrotor teams.")
    from . import __version__

    p.add_argument("--version", action="version", version=f"flatform {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reproduce", help="run a paper preset (all variants) and write figures, data and a report")
    r.add_argument("name", nargs="?", help="preset name (see --list)")
    r.add_argument("--out", help="output folder (default out/NAME)")
    r.add_argument("--list", action="store_true", help="list the presets, one a line, faithful ones marked")
    r.add_argument("--variant", action="append", help="run only this variant (repeatable)")
    r.set_defaults(func=cmd_reproduce)

    d = sub.add_parser("demo", help="the main job: reproduce the paper's presets into out/")
    d.add_argument("--out", default="out")
    d.add_argument("--presets", nargs="+", default=["paper-simulation", "paper-simulation-stable", "paper-experiment", "paper-experiment-stable", "aggressive"])
    d.set_defaults(func=cmd_demo)

    u = sub.add_parser("run", help="run one scenario (TOML file or preset name) and write its outputs")
    u.add_argument("scenario")
    u.add_argument("--out", required=True)
    u.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a scenario field, e.g. controller.gains.bandwidth=2.0")
    u.add_argument("--backend", choices=["numba", "numpy"])
    u.set_defaults(func=cmd_run)

    a = sub.add_parser("analyze", help="stability and convergence analysis of a scenario")
    a.add_argument("scenario")
    a.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a.add_argument("--compact", action="store_true", help=argparse.SUPPRESS)
    a.add_argument("--set", action="append", metavar="FIELD=VALUE")
    a.set_defaults(func=cmd_analyze)

    s = sub.add_parser("presets", help="list every named scenario")
    s.set_defaults(func=cmd_presets)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlatformError as exc:
        print(f"flatform: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, TypeError) as exc:
        # pydantic ValidationError is a ValueError
        from .scenario_io import format_validation_error

        msg = format_validation_error(exc)
        print(f"flatform: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flatform: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

