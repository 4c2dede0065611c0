"""
The gain service's design session: one accepted design, candidates checked before they apply.

No ROS in here. The gain service node hands a session the design parameters a set request
changes (``propose``); the session merges them into the accepted values, checks them
(:class:`DesignRequest`), solves (re-using the DPP problem while the options are unchanged) and
keeps the result as the pending candidate. ``commit`` makes the candidate the accepted design;
a refused proposal changes nothing. Values equal to the accepted ones are accepted without a
solve. The LMI designer checks every gain it returns (``lmi.LmiDesigner._checked``: the
controller's own test at every plant of the polytope), so no check is repeated here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from ipc_control.design.lmi import DesignResult, LmiDesigner
from ipc_control.design.request import DESIGN_PARAMETERS, DesignRequest
from ipc_lmi.errors import DesignInputError, IpcLmiError
from ipc_lmi.physical import PhysicalParams
import numpy as np


@dataclass(frozen=True)
class Design:
    """An accepted design: its inputs, the DPP designer that solved it, and the result."""

    request: DesignRequest
    designer: LmiDesigner
    result: DesignResult


@dataclass(frozen=True)
class Proposal:
    """The answer to one proposal: accepted or not, and the sentence that says why."""

    accepted: bool
    message: str
    solved: bool = False      # False: refused, or equal to the accepted design (no solve)


def plain(value: Any) -> Any:
    """Return a parameter value as plain Python (rclpy hands arrays as ``array.array``)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def format_gain(gain: object) -> str:
    """Format a gain row with four decimals."""
    return '[' + ', '.join(f'{float(k):.4f}' for k in gain) + ']'


def _format_value(value: Any) -> str:
    value = plain(value)
    if isinstance(value, list):
        return '[' + ', '.join(_format_value(v) for v in value) + ']'
    if isinstance(value, float):
        return f'{value:.6g}'
    return repr(value) if isinstance(value, str) else str(value)


def _complex(value: complex) -> str:
    if abs(value.imag) < 1e-12:
        return f'{value.real:.4g}'
    return f'{value.real:.4g}{value.imag:+.4g}j'


def summary(result: DesignResult) -> str:
    """Return a one-line summary of a design result for logs."""
    poles = ', '.join(_complex(p) for p in result.eigenvalues)
    return (f'K={format_gain(result.K)}, gamma={result.gamma:.6g}, poles [{poles}], '
            f'solve {result.solve_time_s * 1e3:.1f} ms')


def poles_text(result: DesignResult) -> str:
    """Return the closed-loop poles as text."""
    return '[' + ', '.join(_complex(p) for p in result.eigenvalues) + ']'


class DesignSession:
    """Own the accepted design of a live gain service and the candidate of one set request."""

    def __init__(self, a: np.ndarray, b: np.ndarray, params: PhysicalParams, rate_hz: float,
                 values: Mapping[str, Any]) -> None:
        """Solve the start-up design from ``values``; raise IpcLmiError if it is refused."""
        self._a, self._b = a, b
        self._params = params
        self._rate_hz = rate_hz
        missing = [name for name in DESIGN_PARAMETERS if name not in values]
        if missing:
            raise DesignInputError(f'design parameters missing: {", ".join(missing)}')
        self._values = {name: plain(values[name]) for name in DESIGN_PARAMETERS}
        self._design = self._solve(DesignRequest.from_parameters(self._values), None)
        self._pending: tuple[dict[str, Any], Design] | None = None
        self.accepted = 0
        self.rejected = 0
        self.last_rejection = ''

    @property
    def design(self) -> Design:
        """Return the accepted one (its gain is the published gain)."""
        return self._design

    @property
    def values(self) -> dict[str, Any]:
        """Return the accepted parameter values of the design, as plain Python."""
        return dict(self._values)

    def _solve(self, request: DesignRequest, current: Design | None) -> Design:
        """Solve ``request``, re-using the current DPP problem when the options are equal."""
        if current is not None and current.request.options_key() == request.options_key():
            designer = current.designer
        else:
            designer = LmiDesigner(self._a, self._b, request.options(self._params),
                                   self._rate_hz)
        return Design(request, designer, designer.solve(request.q_matrix, request.r,
                                                        request.x0))

    def propose(self, changes: Mapping[str, Any]) -> Proposal:
        """
        Check and solve the accepted values with ``changes``; keep the result as the candidate.

        Names outside the design parameters are ignored. A refusal counts, names the values
        asked for and kept, and leaves everything as it was.
        """
        self._pending = None
        changes = {name: plain(value) for name, value in changes.items()
                   if name in DESIGN_PARAMETERS}
        if not changes:
            return Proposal(True, 'no design parameter changed')
        asked = ', '.join(f'{name}={_format_value(value)}' for name, value in changes.items())
        values = {**self._values, **changes}
        try:
            request = DesignRequest.from_parameters(values)
            if request == self._design.request:
                self._values = values
                return Proposal(True, f'{asked}: the accepted design already (no new solve)')
            design = self._solve(request, self._design)
        except IpcLmiError as err:
            kept = ', '.join(f'{name}={_format_value(self._values[name])}' for name in changes)
            reason = (f'refused {asked}: {err}; kept {kept} and the published gain '
                      f'K={format_gain(self._design.result.K)}')
            self.rejected += 1
            self.last_rejection = reason
            return Proposal(False, reason)
        self._pending = (values, design)
        how = ('new problem for changed options' if design.designer is not self._design.designer
               else 're-solved')
        return Proposal(True, f'accepted {asked} ({how}; was {self._design.request.describe()})'
                              f': {summary(design.result)}', solved=True)

    def commit(self) -> Design | None:
        """Make the candidate the accepted design; return it, or None if there was none."""
        if self._pending is None:
            return None
        self._values, self._design = self._pending
        self._pending = None
        self.accepted += 1
        return self._design
