"""Controllers: the paper's flatness laws and the baselines it contrasts with."""

from .base import CascadedGains, Controller, FlatnessGains, Guidance, gains_from_poles, hurwitz_poles, is_hurwitz
from .baselines import CascadedController
from .flatness import FlatnessController, torque_map

__all__ = [
    "CascadedController",
    "CascadedGains",
    "Controller",
    "FlatnessController",
    "FlatnessGains",
    "Guidance",
    "gains_from_poles",
    "hurwitz_poles",
    "is_hurwitz",
    "torque_map",
]
