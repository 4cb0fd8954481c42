"""Loading and writing scenarios: TOML files and preset names, with clear errors."""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .errors import ScenarioError
from .scenario import Scenario

__all__ = ["load_scenario", "scenario_from_toml", "scenario_to_toml", "format_validation_error"]


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(scenario)"


def format_validation_error(exc: Exception) -> str:
    """One readable line per problem: ``field.path: message (got VALUE)``."""
    if isinstance(exc, ValidationError):
        parts = []
        for err in exc.errors():
            loc = tuple(p for p in err.get("loc", ()) if not (isinstance(p, str) and p.startswith("function-")))
            msg = err.get("msg", "invalid")
            if err.get("type") == "extra_forbidden":
                msg = "unknown key (check the spelling; `flatform init` writes every valid key)"
            got = err.get("input")
            got_s = "" if isinstance(got, dict) else f" (got {got!r})"
            parts.append(f"{_loc(loc)}: {msg}{got_s}")
        return "; ".join(parts)
    return str(exc)


def scenario_from_dict(data: dict[str, Any], source: str = "scenario") -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {format_validation_error(exc)}") from None


def scenario_from_toml(text: str, source: str = "scenario") -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    return scenario_from_dict(data, source)


def load_scenario(spec: str | os.PathLike) -> Scenario:
    """A scenario from a TOML file path or a preset name (``flatform presets`` lists them)."""
    from .presets import get_scenario, scenario_presets

    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError(f"scenario file {str(p)!r} does not exist")
        return scenario_from_toml(p.read_text(encoding="utf-8"), source=str(p))
    names = scenario_presets()
    if str(spec) in names:
        return get_scenario(str(spec))
    raise ScenarioError(f"{str(spec)!r} is neither a .toml file nor a preset; presets: {sorted(names)}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {v!r} to TOML")


def scenario_to_toml(sc: Scenario) -> str:
    """TOML text that loads back to the same scenario (None fields are omitted)."""
    data = sc.model_dump(mode="python")
    lines: list[str] = []

    def emit(table: dict[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and v is not None}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        if prefix and scalars:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        if scalars:
            lines.append("")
        for k, v in subs.items():
            emit(v, f"{prefix}.{k}" if prefix else k)

    emit(data, "")
    return "\n".join(lines) + "\n"
