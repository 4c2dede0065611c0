"""
The gain service's design session: one accepted design, candidates checked before they apply.

No ROS in here. The gain service node hands a session the design parameters a set request changes
(``propose``); the session merges them into the accepted values, checks them
(:class:`DesignRequest`), solves (re-using the DPP problem while the options are unchanged) and
keeps the result as the pending candidate. ``commit`` makes the candidate the accepted design; a
refused proposal changes nothing. Values equal to the accepted ones are accepted without a solve.
``gain_file`` switches the published gain to a gain file (e.g. the spec-designed
``config/gain_spec.yaml`` of ``design --config config/design_spec.yaml``), checked like a design;
``''`` switches back to the design of the parameters. Every gain is checked with the session's
``GainPolicy``, the controller's (the node builds both from the same parameters): the LMI
designer checks every gain it returns (``lmi.LmiDesigner._checked``: ``check_gain`` with that
policy at every plant of the polytope), a gain file is checked here with it; so the service
publishes no gain the controller would refuse for a margin.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping

from ipc_control.design.gain_check import (
    check_gain, DEFAULT_GAIN_POLICY, GainCheck, GainPolicy)
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.lmi import DesignResult, LmiDesigner
from ipc_control.design.request import DESIGN_PARAMETERS, DesignRequest
from ipc_lmi.bounded_log import clip
from ipc_lmi.errors import DesignInputError, IpcLmiError
from ipc_lmi.physical import default_config_dir, PhysicalParams
import numpy as np

# The parameter that switches the published gain to a gain file ('' = the LMI design).
GAIN_FILE_PARAMETER = 'gain_file'
# How much of an asked gain file name a refusal repeats (characters).
NAME_SHOWN = 120


@dataclass(frozen=True)
class Design:
    """An accepted design: its inputs, the DPP designer that solved it, and the result."""

    request: DesignRequest
    designer: LmiDesigner
    result: DesignResult


@dataclass(frozen=True)
class FileGain:
    """A gain published from a gain file instead of the session's own design."""

    path: Path
    K: np.ndarray
    check: GainCheck


def resolve_gain_file(name: str) -> Path:
    """
    Return the gain file ``name`` (``~`` and ``$VARS`` expanded).

    A relative name that does not exist from the working directory is looked up in the
    package's config folder, so ``gain_spec.yaml`` and ``config/gain_spec.yaml`` both work.
    """
    path = Path(os.path.expandvars(os.path.expanduser(name)))
    if path.is_absolute() or _exists(path):
        return path
    shipped = default_config_dir() / path.name
    return shipped if _exists(shipped) else path


def _exists(path: Path) -> bool:
    """Whether ``path`` exists; False for a name the OS refuses (too long, a NUL byte)."""
    try:
        return path.exists()
    except (OSError, ValueError):
        return False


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


def format_gain(gain: Iterable[Any]) -> str:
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
                 values: Mapping[str, Any], policy: GainPolicy = DEFAULT_GAIN_POLICY) -> None:
        """
        Solve the start-up design from ``values``; raise IpcLmiError if it is refused.

        ``policy`` is what every published gain must meet: the controller's gain policy.
        """
        self._a, self._b = a, b
        self._params = params
        self._rate_hz = rate_hz
        self._policy = policy
        missing = [name for name in DESIGN_PARAMETERS if name not in values]
        if missing:
            raise DesignInputError(f'design parameters missing: {", ".join(missing)}')
        self._values = {name: plain(values[name]) for name in DESIGN_PARAMETERS}
        self._design = self._solve(DesignRequest.from_parameters(self._values), None)
        self._pending: tuple[dict[str, Any], Design] | None = None
        self._file: FileGain | None = None
        # The gain file a proposal switches to: a FileGain, None (back to the design) or
        # False (no change asked).
        self._pending_file: FileGain | None | Literal[False] = False
        self.accepted = 0
        self.rejected = 0
        self.last_rejection = ''

    @property
    def design(self) -> Design:
        """Return the accepted one (its gain is the published gain)."""
        return self._design

    @property
    def file_gain(self) -> FileGain | None:
        """Return the gain file in force, or None while the design's gain is published."""
        return self._file

    @property
    def published_gain(self) -> np.ndarray:
        """Return the gain to publish: the gain file's while one is in force, else the design's."""
        return self._file.K if self._file is not None else self._design.result.K

    @property
    def source(self) -> str:
        """Say where the published gain comes from."""
        if self._file is not None:
            return f'gain file {self._file.path}'
        return f'LMI design ({self._design.request.describe()})'

    @property
    def policy(self) -> GainPolicy:
        """Return the gain policy every design and gain file is checked with."""
        return self._policy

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
                                   self._rate_hz, self._policy)
        return Design(request, designer, designer.solve(request.q_matrix, request.r,
                                                        request.x0))

    def propose(self, changes: Mapping[str, Any]) -> Proposal:
        """
        Check and solve the accepted values with ``changes``; keep the result as the candidate.

        Names outside the design parameters and ``gain_file`` are ignored. A refusal counts,
        names the values asked for and kept, and leaves everything as it was.
        """
        self._pending = None
        self._pending_file = False
        if GAIN_FILE_PARAMETER in changes:
            return self._propose_file(str(changes[GAIN_FILE_PARAMETER]), changes)
        if self._file is not None and any(name in DESIGN_PARAMETERS for name in changes):
            return self._refuse(
                ', '.join(f'{n}={_format_value(v)}' for n, v in changes.items()),
                f"the gain file {self._file.path} is in force; set gain_file to '' to "
                'design from the parameters again', [n for n in changes if n in self._values])
        return self._propose_design(changes)

    def _propose_design(self, changes: Mapping[str, Any]) -> Proposal:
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
            return self._refuse(asked, str(err), list(changes))
        self._pending = (values, design)
        how = ('new problem for changed options' if design.designer is not self._design.designer
               else 're-solved')
        return Proposal(True, f'accepted {asked} ({how}; was {self._design.request.describe()})'
                              f': {summary(design.result)}', solved=True)

    def _propose_file(self, name: str, changes: Mapping[str, Any]) -> Proposal:
        """Switch to the gain file ``name`` ('' = back to the design), with other changes."""
        asked = f'gain_file={clip(repr(name), NAME_SHOWN)}'
        others = {n: v for n, v in changes.items() if n != GAIN_FILE_PARAMETER}
        if not name and self._file is None:
            return self._propose_design(others)   # already on the design: nothing switches
        if name and self._file is not None and resolve_gain_file(name) == self._file.path:
            return Proposal(True, f'{asked}: the gain file in force already (no change)')
        if not name:
            proposal = self._propose_design(others) if others else Proposal(True, '')
            if not proposal.accepted:
                return proposal
            self._pending_file = None
            design = self._pending[1] if self._pending is not None else self._design
            return Proposal(True, f'accepted {asked}: back to the LMI design, '
                                  f'K={format_gain(design.result.K)}', solved=proposal.solved)
        if any(n in DESIGN_PARAMETERS for n in others):
            return self._refuse(asked, 'a gain file and design parameters cannot change in one '
                                'request', [n for n in others if n in self._values])
        try:
            path = resolve_gain_file(name)
            gain = read_gain_file(path).K
            check = check_gain(gain, self._a, self._b, self._rate_hz, self._policy)
        except IpcLmiError as err:
            return self._refuse(asked, str(err), [])
        self._pending_file = FileGain(path, gain, check)
        return Proposal(True, f'accepted {asked}: K={format_gain(gain)} from {path} (sampled '
                              f'spectral radius {check.sampled_spectral_radius:.5f})',
                        solved=True)

    def _refuse(self, asked: str, why: str, kept_names: list[str]) -> Proposal:
        kept = ''.join(f'{name}={_format_value(self._values[name])}, ' for name in kept_names)
        reason = (f'refused {asked}: {why}; kept {kept}the published gain '
                  f'K={format_gain(self.published_gain)}')
        self.rejected += 1
        self.last_rejection = reason
        return Proposal(False, reason)

    def commit(self) -> Design | None:
        """Make the candidate (design or gain file) accepted; return the design, None if none."""
        changed = False
        if self._pending is not None:
            self._values, self._design = self._pending
            self._pending = None
            changed = True
        if self._pending_file is not False:
            self._file = self._pending_file or None
            self._pending_file = False
            changed = True
        if not changed:
            return None
        self.accepted += 1
        return self._design
