"""
The project's own exceptions: every expected failure is one of these, with a reason.

One family, built on the built-in types like python-control's ``ControlDimension(ValueError)``:
``except IpcLmiError`` catches every failure the project raises on purpose, and code that knows
nothing of ipc_lmi still catches a bad value as ``ValueError``, a failed solve as
``RuntimeError`` and a node that did not answer as ``TimeoutError``.
"""
from __future__ import annotations


class IpcLmiError(Exception):
    """Base of every error ipc_lmi raises on purpose."""


class ConfigError(IpcLmiError, ValueError):
    """A configuration file or value is missing, malformed or out of range."""


class DesignInputError(IpcLmiError, ValueError):
    """An LMI design input (A, B, Q, R, x0, options) is invalid; nothing was solved."""


class DesignInfeasibleError(IpcLmiError, RuntimeError):
    """The LMI problem has no solution for the requested options."""


class SolverFailureError(IpcLmiError, RuntimeError):
    """The solver failed or returned a status other than optimal (e.g. inaccurate)."""


class GainRejectedError(IpcLmiError, ValueError):
    """A gain failed its checks (finite, bounded, closed-loop stable) and must not be used."""


class BagError(IpcLmiError, ValueError):
    """A bag is missing, unreadable, truncated or lacks what the analysis needs."""


class SignalError(IpcLmiError, ValueError):
    """A signal handed to a metric is malformed (shape, length, non-finite, unordered time)."""


class NodeTimeoutError(IpcLmiError, TimeoutError):
    """A ROS node did not answer (services, a call) within the time allowed."""


class ProcessError(IpcLmiError, RuntimeError):
    """A process the project starts, or a resource it needs (a free ROS domain), failed."""
