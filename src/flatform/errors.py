"""Exceptions raised by flatform.

Every error raised at a public entry point names the offending field, the bad value and
what is allowed, so that a user never has to read a traceback from inside numpy.
"""

from __future__ import annotations

__all__ = [
    "FlatformError",
    "GraphError",
    "ParameterError",
    "ReferenceError_",
    "TrajectoryError",
    "ScenarioError",
    "SingularityError",
    "FlatformWarning",
    "UnstableConfigurationWarning",
]


class FlatformError(Exception):
    """Base class of every exception raised by flatform."""


class ParameterError(FlatformError, ValueError):
    """A numeric parameter is out of its allowed range (mass <= 0, non-finite gain, ...)."""


class GraphError(FlatformError, ValueError):
    """The interaction graph violates an assumption of section 2 (self-loop, leaderless component...)."""


class ReferenceError_(FlatformError, ValueError):
    """A reference trajectory is ill-defined (too few waypoints, non-monotonic times, ...).

    Named with a trailing underscore so it does not shadow the builtin ``ReferenceError``;
    it is exported as ``flatform.TrajectoryError``.
    """


class ScenarioError(FlatformError, ValueError):
    """A scenario file or override is invalid; the message names the field path."""


class SingularityError(FlatformError, ArithmeticError):
    """The state is at a singularity of the Euler-angle model (|theta| = pi/2) or of the flat map."""


class FlatformWarning(UserWarning):
    """Base class of flatform's warnings."""


class UnstableConfigurationWarning(FlatformWarning):
    """The linearized analysis predicts that a configuration is unstable."""


TrajectoryError = ReferenceError_
