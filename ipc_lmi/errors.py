"""The project's own exceptions: every expected failure is one of these, with a reason."""
from __future__ import annotations


class IpcLmiError(Exception):
    """Base of every error ipc_lmi raises on purpose."""


class ConfigError(IpcLmiError):
    """A configuration file or value is missing, malformed or out of range."""


class DesignInputError(IpcLmiError):
    """An LMI design input (A, B, Q, R, x0, options) is invalid; nothing was solved."""


class DesignInfeasibleError(IpcLmiError):
    """The LMI problem has no solution for the requested options."""


class SolverFailureError(IpcLmiError):
    """The solver failed or returned a status other than optimal (e.g. inaccurate)."""


class GainRejectedError(IpcLmiError):
    """A gain failed its checks (finite, bounded, closed-loop stable) and must not be used."""


class BagError(IpcLmiError):
    """A bag is missing, unreadable, truncated or lacks what the analysis needs."""
