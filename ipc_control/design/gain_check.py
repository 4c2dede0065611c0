"""
Checks every gain must pass before it is returned by a design or applied by a controller.

A gain ``K`` (``u = K x``) is accepted only if it is finite and bounded, ``A + B K`` is Hurwitz
with a margin (its slowest pole at most ``-min_decay_rate``), and the loop sampled at the
control rate stays stable with a margin (spectral radius at most ``max_spectral_radius``): zero-
order hold on the input and one sample of delay (the command computed from the state at step k
is applied from step k + 1).

The figures of these checks are one :class:`GainPolicy`, the same for the gain service (every
design and gain file it publishes) and the controller (every gain it applies): both nodes
declare its parameters from ``GAIN_POLICY_PARAMETERS`` and build it with
:func:`gain_policy_from`, so the service refuses what the controller would refuse.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable

from ipc_lmi.errors import ConfigError, GainRejectedError
from ipc_lmi.parameters import DOUBLE, ParameterSpec
import numpy as np
from scipy.linalg import expm

# Larger entries mean a design that saturates on sensor noise; no sane gain here comes close.
DEFAULT_GAIN_LIMIT = 1.0e4
# Stability margins. A gain whose slowest pole is at -7e-5 1/s (K_x = 0.0003) is "stable" but
# the cart never returns: every gain must bring each mode down by e within 10 s. The paper's
# slowest pole is -1.17 1/s (radius 0.9942 sampled at 200 Hz); 0.9999 is that 10 s decay
# sampled at 1 kHz, the fastest loop rate.
DEFAULT_MIN_DECAY_RATE = 0.1        # 1/s
DEFAULT_MAX_SPECTRAL_RADIUS = 0.9999
# The ranges of the policy's parameters.
MAX_MIN_DECAY_RATE = 100.0          # 1/s


@dataclass(frozen=True)
class GainPolicy:
    """
    What every gain must meet: entries within ``gain_limit`` and both stability margins.

    ``min_decay_rate`` (1/s): the slowest pole of ``A + B K`` at most ``-min_decay_rate``;
    ``max_spectral_radius``: the loop sampled at the control rate, with one sample of delay,
    has a spectral radius at most this (< 1 is stable).
    """

    gain_limit: float = DEFAULT_GAIN_LIMIT
    min_decay_rate: float = DEFAULT_MIN_DECAY_RATE
    max_spectral_radius: float = DEFAULT_MAX_SPECTRAL_RADIUS

    def __post_init__(self) -> None:
        """Refuse figures that are not numbers in their ranges."""
        for name in ('gain_limit', 'min_decay_rate', 'max_spectral_radius'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value)):
                raise ConfigError(f'gain policy: {name} must be a finite number, got {value!r}')
        if not self.gain_limit > 0.0:
            raise ConfigError(f'gain policy: gain_limit must be > 0, got {self.gain_limit}')
        if not 0.0 <= self.min_decay_rate <= MAX_MIN_DECAY_RATE:
            raise ConfigError(f'gain policy: min_decay_rate must be in [0, '
                              f'{MAX_MIN_DECAY_RATE:g}] 1/s, got {self.min_decay_rate}')
        if not 0.0 <= self.max_spectral_radius <= 1.0:
            raise ConfigError(f'gain policy: max_spectral_radius must be in [0, 1], got '
                              f'{self.max_spectral_radius}')

    def describe(self) -> str:
        """Return the policy in one line, for logs."""
        return (f'gain policy: |K| <= {self.gain_limit:g}, slowest pole <= '
                f'-{self.min_decay_rate:g} 1/s, sampled spectral radius <= '
                f'{self.max_spectral_radius:g}')


DEFAULT_GAIN_POLICY = GainPolicy()

# The policy's ROS parameters: declared from these very entries by the controller and the gain
# service (read-only; their values come from config/gain_policy.yaml, given to both nodes).
# gain_limit is no parameter: every node uses the default.
GAIN_POLICY_PARAMETERS = (
    ParameterSpec(
        'min_decay_rate', DEFAULT_MIN_DECAY_RATE, DOUBLE, '1/s',
        'stability margin of every gain (the gain policy, the same for the controller and the '
        'gain service): its slowest closed-loop pole at most -min_decay_rate (1/s)',
        read_only=True, bounds=(0.0, MAX_MIN_DECAY_RATE)),
    ParameterSpec(
        'max_spectral_radius', DEFAULT_MAX_SPECTRAL_RADIUS, DOUBLE, '',
        'stability margin of every gain (the gain policy, the same for the controller and the '
        'gain service): spectral radius of the loop sampled at rate_hz with one sample of '
        'delay at most this', read_only=True, bounds=(0.0, 1.0)),
)
GAIN_POLICY_NAMES = tuple(spec.name for spec in GAIN_POLICY_PARAMETERS)


def gain_policy_from(value: Callable[[str], Any]) -> GainPolicy:
    """Return the policy of a node's parameters; ``value(name)`` reads one of them."""
    return GainPolicy(**{name: value(name) for name in GAIN_POLICY_NAMES})


@dataclass(frozen=True)
class GainCheck:
    """Evidence that a gain is safe: continuous and sampled closed-loop spectra."""

    continuous_eigenvalues: np.ndarray
    sampled_spectral_radius: float
    rate_hz: float


def as_gain_row(gain: object, n_states: int = 4) -> np.ndarray:
    """Convert a gain given as a sequence or array to a float row of ``n_states`` entries."""
    try:
        row = np.asarray(gain, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise GainRejectedError(f'gain is not numeric: {gain!r}') from err
    if row.size != n_states:
        raise GainRejectedError(f'gain must have {n_states} entries, got {row.size}')
    return row


def discretise_zoh(a: np.ndarray, b: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``xdot = A x + B u`` at ``rate_hz``."""
    n, m = a.shape[0], b.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    phi = expm(block / rate_hz)
    return phi[:n, :n], phi[:n, n:]


def sampled_loop_with_delay(a: np.ndarray, b: np.ndarray, gain: np.ndarray,
                            rate_hz: float) -> np.ndarray:
    """
    Return the closed-loop matrix of the sampled loop with one sample of input delay.

    State ``[x_k, u_{k-1}]``: ``x_{k+1} = Ad x_k + Bd u_{k-1}``, ``u_k = K x_k``.
    """
    ad, bd = discretise_zoh(a, b, rate_hz)
    n, m = ad.shape[0], bd.shape[1]
    loop = np.zeros((n + m, n + m))
    loop[:n, :n] = ad
    loop[:n, n:] = bd
    loop[n:, :n] = gain.reshape(m, n)
    return loop


def check_gain(gain: object, a: np.ndarray, b: np.ndarray, rate_hz: float = 200.0,
               policy: GainPolicy = DEFAULT_GAIN_POLICY) -> GainCheck:
    """Raise GainRejectedError unless ``gain`` is finite, bounded and meets ``policy``."""
    gain_limit = policy.gain_limit
    min_decay_rate = policy.min_decay_rate
    max_spectral_radius = policy.max_spectral_radius
    row = as_gain_row(gain, a.shape[0])
    if not np.all(np.isfinite(row)):
        raise GainRejectedError(f'gain has non-finite entries: {row.tolist()}')
    if np.max(np.abs(row)) > gain_limit:
        raise GainRejectedError(
            f'gain entry {np.max(np.abs(row)):.3g} exceeds the limit {gain_limit:.3g}')
    if not (np.isfinite(rate_hz) and rate_hz > 0.0):
        raise GainRejectedError(f'control rate must be > 0 Hz, got {rate_hz}')
    eigenvalues = np.linalg.eigvals(a + b @ row.reshape(1, -1))
    slowest = float(np.max(eigenvalues.real))
    if slowest >= 0.0:
        raise GainRejectedError(f'A + B K is not Hurwitz: largest real part {slowest:.4g}')
    if slowest > -min_decay_rate:
        raise GainRejectedError(
            f'slowest closed-loop pole {slowest:.4g} 1/s is slower than the margin '
            f'-{min_decay_rate:g} 1/s (min_decay_rate)')
    radius = float(np.max(np.abs(np.linalg.eigvals(
        sampled_loop_with_delay(a, b, row, rate_hz)))))
    if radius >= 1.0:
        raise GainRejectedError(
            f'loop sampled at {rate_hz:g} Hz with one sample of delay is unstable '
            f'(spectral radius {radius:.4f})')
    if radius > max_spectral_radius:
        raise GainRejectedError(
            f'loop sampled at {rate_hz:g} Hz with one sample of delay has spectral radius '
            f'{radius:.6f}, above the margin {max_spectral_radius:g} (max_spectral_radius)')
    return GainCheck(eigenvalues, radius, rate_hz)
