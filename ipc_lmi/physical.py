"""
The robot's physical parameters and the YAML files they come from.

Both the controller design and the simulator start from these numbers: the cart, the uniform
rod pivoted at its end and the DC motor of eq. (3), in SI units.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from pathlib import Path
from typing import Any, Mapping

from ipc_lmi.errors import ConfigError
from ipc_lmi.untrusted_file import read_bounded_text, UntrustedFileError
import yaml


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


# PyYAML's safe loader in C (libyaml) when the wheel has it: the same documents, ~20x faster.
SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def read_yaml_file(path: str | Path, what: str) -> Any:
    """
    Parse a YAML file; ConfigError saying ``what`` could not be read or parsed, and why.

    The file is read as untrusted (``ipc_lmi.untrusted_file``: a regular file of bounded size,
    never blocking), and a syntax error is reported by line and column only: the parser's own
    message quotes the lines around it, and a refusal must not echo a file's contents.
    """
    text = read_bounded_text(path, what)
    try:
        return yaml.load(text, Loader=SAFE_LOADER)
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise UntrustedFileError(
            f'{what} {Path(path)} is not valid YAML ({type(err).__name__}{where})') from None


def load_physical_params(path: str | Path) -> PhysicalParams:
    """Read physical parameters from a YAML file such as ``config/physical.yaml``."""
    data = read_yaml_file(path, 'physical parameters')
    return PhysicalParams.from_mapping(data, source=str(path))


def default_config_dir() -> Path:
    """Return the installed ``share/ipc_lmi/config`` folder, or the source tree's ``config``."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('ipc_lmi')) / 'config'
    except (ImportError, LookupError):
        return Path(__file__).resolve().parent.parent / 'config'
