"""Simulator: compiled engine and numpy reference backend."""

from .engine import ExitStatus, Simulator, simulate, simulate_batch

__all__ = ["ExitStatus", "Simulator", "simulate", "simulate_batch"]
