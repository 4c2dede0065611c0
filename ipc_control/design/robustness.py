"""
Monte-Carlo robustness of a gain: the share of randomly perturbed plants it stabilises.

Each sample scales the physical parameters by independent uniform factors, linearises the
perturbed plant and checks the loop as the controller runs it: zero-order hold at the control
rate with one sample of delay (``gain_check.sampled_loop_with_delay``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Mapping

from ipc_control.design.gain_check import sampled_loop_with_delay
from ipc_control.design.model import linearise
from ipc_lmi.physical import PhysicalParams
import numpy as np

# Default perturbation box: relative half-widths of a uniform distribution around nominal.
DEFAULT_SPREAD: Mapping[str, float] = {
    'cart_mass': 0.2,
    'rod_mass': 0.2,
    'rod_half_length': 0.1,
    'motor_alpha': 0.2,
    'motor_beta': 0.2,
}


@dataclass(frozen=True)
class SweepResult:
    """Outcome of a sweep: how many samples each gain stabilised."""

    n_samples: int
    stabilised: dict[str, int]
    spread: dict[str, float]
    seed: int

    def share(self, name: str) -> float:
        return self.stabilised[name] / self.n_samples


def sample_plants(nominal: PhysicalParams, n_samples: int, spread: Mapping[str, float],
                  seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Draw ``n_samples`` perturbed plants and return their linearised (A, B)."""
    rng = np.random.default_rng(seed)
    names = sorted(spread)
    factors = 1.0 + rng.uniform(-1.0, 1.0, size=(n_samples, len(names))) * np.array(
        [spread[n] for n in names])
    return [linearise(nominal.scaled(**dict(zip(names, row)))) for row in factors]


def is_stabilised(gain: np.ndarray, a: np.ndarray, b: np.ndarray, rate_hz: float) -> bool:
    """Check that the sampled loop with one sample of delay has spectral radius < 1."""
    loop = sampled_loop_with_delay(a, b, np.asarray(gain, dtype=float), rate_hz)
    return bool(np.max(np.abs(np.linalg.eigvals(loop))) < 1.0)


def robustness_sweep(gains: Mapping[str, np.ndarray], nominal: PhysicalParams,
                     n_samples: int = 1000, spread: Mapping[str, float] = DEFAULT_SPREAD,
                     rate_hz: float = 200.0, seed: int = 0,
                     progress: Callable[[Iterable], Iterable] = iter) -> SweepResult:
    """Count, for each named gain, the perturbed plants whose sampled loop it stabilises."""
    plants = sample_plants(nominal, n_samples, spread, seed)
    counts = {name: 0 for name in gains}
    for a, b in progress(plants):
        for name, gain in gains.items():
            counts[name] += is_stabilised(gain, a, b, rate_hz)
    return SweepResult(n_samples, counts, dict(spread), seed)
