"""
Linearised cart-pendulum model of the paper (eqs. 1-3, 11): physical parameters to (A, B).

State ``x = [x, xdot, theta, thetadot]``, input ``u = V`` (volts). ``theta = 0`` is upright and
positive theta tilts the top of the rod toward +x, so a positive cart acceleration gives a
negative ``thetaddot``. The motor force is ``F = alpha V - beta xdot`` (eq. 3).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from pathlib import Path
from typing import Any, Mapping

from ipc_control.errors import ConfigError
import numpy as np
import yaml

# The paper's numeric model (eq. 11 with the values of Section IV): the ground truth.
PAPER_A = np.array([
    [0.0, 1.0, 0.0, 0.0],
    [0.0, -15.14, -3.04, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [0.0, 37.23, 31.61, 0.0],
])
PAPER_B = np.array([[0.0], [3.39], [0.0], [-8.33]])
PAPER_Q = np.diag([100.0, 1.0, 2000.0, 1.0])
PAPER_R = np.array([[1.0]])
PAPER_K = np.array([9.9998, 16.5573, 64.5656, 9.2759])

STATE_NAMES = ('x', 'xdot', 'theta', 'thetadot')


@dataclass(frozen=True)
class PhysicalParams:
    """Cart, uniform rod pivoted at its end, and the DC motor of eq. (3), in SI units."""

    cart_mass: float
    rod_mass: float
    rod_half_length: float
    motor_alpha: float
    motor_beta: float
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f'{item.name} must be a number, got {value!r}')
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f'{item.name} must be finite and > 0, got {value!r}')

    @property
    def rod_inertia_about_pivot(self) -> float:
        """J = I + m l^2 = 4/3 m l^2 for a uniform rod of half-length l."""
        return 4.0 / 3.0 * self.rod_mass * self.rod_half_length ** 2

    def scaled(self, **factors: float) -> PhysicalParams:
        """Return a copy with some fields multiplied by factors, e.g. ``rod_mass=1.2``."""
        values = asdict(self)
        for name, factor in factors.items():
            if name not in values:
                raise ConfigError(f'unknown physical parameter {name!r}')
            values[name] *= factor
        return PhysicalParams(**values)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = 'physical parameters') -> (
            PhysicalParams):
        """Build from a mapping (e.g. parsed YAML), naming the offending field on error."""
        if not isinstance(data, Mapping):
            raise ConfigError(f'{source}: expected a mapping of parameter names to numbers')
        names = {item.name for item in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f'{source}: unknown field(s) {", ".join(unknown)}')
        missing = sorted(n for n in names - set(data) if n != 'gravity')
        if missing:
            raise ConfigError(f'{source}: missing field(s) {", ".join(missing)}')
        try:
            return cls(**{k: data[k] for k in data})
        except ConfigError as err:
            raise ConfigError(f'{source}: {err}') from err


def read_yaml_file(path: str | Path, what: str) -> Any:
    """Parse a YAML file; ConfigError saying ``what`` could not be read or parsed, and why."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f'cannot read {what} {path}: {err.strerror or err}') from err
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        reason = ' '.join(str(err).split())
        raise ConfigError(f'{what} {path} is not valid YAML: {reason}') from err


def load_physical_params(path: str | Path) -> PhysicalParams:
    """Read physical parameters from a YAML file such as ``config/physical.yaml``."""
    data = read_yaml_file(path, 'physical parameters')
    return PhysicalParams.from_mapping(data, source=str(path))


def linearise(params: PhysicalParams) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of the model linearised about upright (design notes, section 4)."""
    m, l, big_m = params.rod_mass, params.rod_half_length, params.cart_mass
    alpha, beta, g = params.motor_alpha, params.motor_beta, params.gravity
    j = params.rod_inertia_about_pivot
    d = j * (big_m + m) - (m * l) ** 2
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    a[1, 1] = -beta * j / d
    a[1, 2] = -(m * l) ** 2 * g / d
    a[3, 1] = beta * m * l / d
    a[3, 2] = m * g * l * (big_m + m) / d
    b = np.zeros((4, 1))
    b[1, 0] = alpha * j / d
    b[3, 0] = -alpha * m * l / d
    return a, b


def default_config_dir() -> Path:
    """Return the installed ``share/ipc_lmi/config`` folder, or the source tree's ``config``."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('ipc_lmi')) / 'config'
    except (ImportError, LookupError):
        return Path(__file__).resolve().parent.parent / 'config'
