"""The ``wind`` section of a scenario: constant wind, a 1-cosine gust, Dryden turbulence.

Off by default (``kind = "none"``). The field (:mod:`flatform.wind`) is the world-frame air
velocity each agent sees, sampled at the start of every control period; the plant's drag
acts on ``v - w``. A wind on a plant without drag has no effect (:func:`wind_warnings`).

==================  =========================  =========================================  =======
field               kinds                      meaning                                    unit
==================  =========================  =========================================  =======
``kind``            all                        none | constant | gust | dryden
``mean``            constant, gust, dryden     mean wind, world frame (Z up)              m/s
``gust_start``      gust                       t0, start of the gust                       s
``gust_duration``   gust                       D, the whole 1-cosine pulse                 s
``gust_amplitude``  gust                       A, the peak (added to ``mean``)             m/s
``altitude``        dryden                     h, for the length scales and intensities    m
``speed_6m``        dryden                     W20, wind speed at 6 m (20 ft); required    m/s
                                               unless ``sigma`` is given
``airspeed``        dryden                     V (default: abs(mean), else W20)            m/s
``sigma``           dryden                     (sigma_u, sigma_v, sigma_w) override        m/s
``length_scale``    dryden                     (L_u, L_v, L_w) override                    m
``seed``            dryden                     the turbulence's seed (default: sim.seed)
==================  =========================  =========================================  =======

MIL-F-8785C's turbulence levels for W20: light 7.7 m/s (15 kt), moderate 15.4 m/s (30 kt),
severe 23.1 m/s (45 kt).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, model_validator

from .paths import FieldError, check_applies, require

__all__ = ["WindModel", "WIND_APPLIES", "wind_warnings"]

_Float = StrictFloat
_NonNeg = Annotated[StrictFloat, Field(ge=0)]
_Pos = Annotated[StrictFloat, Field(gt=0)]

#: the fields each wind kind uses (the models' APPLIES entry of the section)
WIND_APPLIES: tuple[str, dict[str, tuple[str, ...]]] = (
    "kind",
    {
        "mean": ("constant", "gust", "dryden"),
        "gust_start": ("gust",),
        "gust_duration": ("gust",),
        "gust_amplitude": ("gust",),
        "altitude": ("dryden",),
        "speed_6m": ("dryden",),
        "airspeed": ("dryden",),
        "sigma": ("dryden",),
        "length_scale": ("dryden",),
        "seed": ("dryden",),
    },
)


class WindModel(BaseModel):
    """The wind every agent sees (:mod:`flatform.wind`); ``kind = "none"`` (default) is no wind."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["none", "constant", "gust", "dryden"] = "none"
    mean: tuple[_Float, _Float, _Float] = (0.0, 0.0, 0.0)  # m/s, world frame
    gust_start: _NonNeg = 0.0  # s
    gust_duration: _Pos = 1.0  # s
    gust_amplitude: tuple[_Float, _Float, _Float] = (0.0, 0.0, 0.0)  # m/s
    altitude: Annotated[StrictFloat, Field(gt=0, le=304.8)] = 5.0  # m (low-altitude model: h <= 1000 ft)
    speed_6m: _NonNeg | None = None  # m/s, W20
    airspeed: _Pos | None = None  # m/s
    sigma: tuple[_NonNeg, _NonNeg, _NonNeg] | None = None  # m/s
    length_scale: tuple[_Pos, _Pos, _Pos] | None = None  # m
    seed: Annotated[StrictInt, Field(ge=0)] | None = None

    @model_validator(mode="after")
    def _check(self) -> "WindModel":
        check_applies(self, *WIND_APPLIES)
        if self.kind == "dryden":
            if self.sigma is None:
                require(self.speed_6m, "speed_6m", "kind = 'dryden' needs speed_6m (W20, the wind speed at 6 m, m/s; light 7.7, moderate 15.4) or sigma")
            if self.airspeed is None and sum(c * c for c in self.mean) == 0 and not self.speed_6m:
                raise FieldError(
                    "airspeed",
                    "kind = 'dryden' with no mean wind and speed_6m = 0 has no speed to carry the turbulence; set airspeed (m/s) or mean",
                )
        return self


def _has_drag(sc: Any) -> bool:
    """True when the scenario's plant has a drag term (a rotor plant whose rotor or parasitic drag is not zero)."""
    plant = getattr(sc, "plant", None)
    if plant is None or plant.is_ideal:
        return False
    try:
        vehicles = [v.build() for v in sc.team.vehicles] if sc.team.vehicles else [sc.team.vehicle.build()]
        built = [plant.build(v) for v in vehicles]
    except Exception:  # an invalid plant is reported by validation, not here
        return True
    return any(p is not None and (np.any(np.asarray(p.rotor_drag) != 0) or np.any(np.asarray(p.parasitic_drag) != 0)) for p in built)


def wind_warnings(sc: Any) -> list[str]:
    """The wind section's warnings: a wind that the plant cannot feel (no drag).

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    list of str
        One line per warning, starting with the field it concerns (empty when fine).
    """
    w = getattr(sc, "wind", None)
    if w is None or w.kind == "none" or _has_drag(sc):
        return []
    return [
        f"wind.kind: {w.kind!r} has no effect on this plant: the wind acts through the drag on v - w and the plant has no drag "
        "(plant drag coefficients are zero or there is no plant section); set the plant's drag or wind.kind = 'none'"
    ]
