"""
The DC drive of eq. (3): cart force from the commanded voltage and the cart's speed.

``F = alpha V - beta xdot``: ``alpha`` (N/V) turns voltage into force, ``beta`` (N s/m) is the
back-EMF and viscous loss. The voltage first goes through the supply: it cannot exceed
``+-supply_voltage``; ``clip`` says whether it had to be cut. No ROS, no pybullet.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import PhysicalParams

DEFAULT_SUPPLY_VOLTAGE = 12.0  # V


class ClippedVoltage(NamedTuple):
    """The voltage the supply can deliver for a command, and whether it was cut."""

    voltage: float
    clipped: bool


@dataclass(frozen=True)
class Motor:
    """Force model of the drive; ``supply_voltage`` bounds the applied voltage."""

    alpha: float
    beta: float
    supply_voltage: float = DEFAULT_SUPPLY_VOLTAGE

    def __post_init__(self) -> None:
        for name in ('alpha', 'beta', 'supply_voltage'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f'motor {name} must be finite and > 0, got {value!r}')

    @classmethod
    def from_params(cls, params: PhysicalParams,
                    supply_voltage: float = DEFAULT_SUPPLY_VOLTAGE) -> Motor:
        """Build the motor of a set of physical parameters."""
        return cls(params.motor_alpha, params.motor_beta, supply_voltage)

    def clip(self, voltage: float) -> ClippedVoltage:
        """
        Limit a finite command to the supply, ``[-supply_voltage, +supply_voltage]``.

        A non-finite command has no meaning here: it raises ConfigError, and the caller
        decides what to apply instead (the plant drops it and keeps its last good command).
        """
        if not math.isfinite(voltage):
            raise ConfigError(f'motor voltage must be finite, got {voltage!r}')
        limit = self.supply_voltage
        if voltage > limit:
            return ClippedVoltage(limit, True)
        if voltage < -limit:
            return ClippedVoltage(-limit, True)
        return ClippedVoltage(float(voltage), False)

    def force(self, voltage: float, cart_velocity: float) -> float:
        """Return ``F = alpha V - beta xdot`` (N) for an applied (already clipped) voltage."""
        return self.alpha * voltage - self.beta * cart_velocity
