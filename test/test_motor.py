"""The motor model of eq. (3): F = alpha V - beta xdot, behind a supply limit."""
from __future__ import annotations

import math

from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import PhysicalParams
from ipc_sim.motor import ClippedVoltage, Motor
import pytest

MOTOR = Motor(alpha=1.8862, beta=8.4271, supply_voltage=12.0)


def test_force_is_alpha_v_minus_beta_xdot() -> None:
    assert MOTOR.force(2.0, 0.0) == pytest.approx(2.0 * 1.8862)
    assert MOTOR.force(0.0, 0.5) == pytest.approx(-0.5 * 8.4271)
    assert MOTOR.force(-3.0, -0.2) == pytest.approx(-3.0 * 1.8862 + 0.2 * 8.4271)


def test_voltage_within_the_supply_passes_unchanged() -> None:
    assert MOTOR.clip(11.5) == ClippedVoltage(11.5, False)
    assert MOTOR.clip(-12.0) == ClippedVoltage(-12.0, False)
    assert MOTOR.clip(0.0) == ClippedVoltage(0.0, False)


@pytest.mark.parametrize('command, applied', [(12.5, 12.0), (1e9, 12.0), (-30.0, -12.0),
                                              (math.inf, None), (-math.inf, None)])
def test_voltage_beyond_the_supply_is_clipped_and_reported(command: float,
                                                           applied: float | None) -> None:
    if applied is None:
        with pytest.raises(ConfigError, match='finite'):
            MOTOR.clip(command)
        return
    assert MOTOR.clip(command) == ClippedVoltage(applied, True)


def test_nan_voltage_is_refused() -> None:
    with pytest.raises(ConfigError, match='finite'):
        MOTOR.clip(math.nan)


def test_from_params_takes_alpha_and_beta_of_the_physical_parameters() -> None:
    params = PhysicalParams(cart_mass=0.5, rod_mass=0.2, rod_half_length=0.3, motor_alpha=2.0,
                            motor_beta=7.0)
    motor = Motor.from_params(params, supply_voltage=24.0)
    assert (motor.alpha, motor.beta, motor.supply_voltage) == (2.0, 7.0, 24.0)


@pytest.mark.parametrize('field', ['alpha', 'beta', 'supply_voltage'])
@pytest.mark.parametrize('value', [0.0, -1.0, math.nan, math.inf])
def test_bad_motor_constants_are_refused(field: str, value: float) -> None:
    values = {'alpha': 1.0, 'beta': 1.0, 'supply_voltage': 12.0, field: value}
    with pytest.raises(ConfigError, match=field):
        Motor(**values)
