"""
URDF of the wheeled robot carrying the pendulum, built from the physical parameters.

Masses, the rod's length and its inertia come from ``PhysicalParams`` (``config/physical.yaml``);
only the visual geometry (box, wheel and rail sizes) is fixed here. Links and joints:

- ``rail`` (fixed base) -> ``cart_joint`` (prismatic along +x, limits = travel limit) -> ``cart``
- ``cart`` -> ``pendulum_joint`` (revolute about +y, limits = the rod's rest stops) -> ``rod``
- ``cart`` -> ``front_wheel_joint`` / ``rear_wheel_joint`` (continuous about +y) -> the axles,
  each carrying two wheels. Their ``<mimic>`` tags (multiplier 1 / wheel radius) tell
  robot_state_publisher that they roll with the cart.

Why the wheels do not change the dynamics: each axle's mass is taken out of the cart body's
mass, so the total translating mass is exactly ``cart_mass`` (the paper's M, wheels included),
and an axle spins about its own centre of mass on a carrier that only translates, so its spin
is a separate, uncoupled degree of freedom. The simulator sets the wheel angles from
``x / wheel_radius`` for display; they never feed back into ``x`` or ``theta``. (Rolling
inertia is part of M in the paper's model, as here; pybullet has no wheel-ground contact.)

The rod is uniform: its inertia about its centre is ``m (2 l)^2 / 12``, so about the pivot it
is ``4/3 m l^2``, as in the model. There are no collision shapes, so nothing but the joints and
our forces acts; load with ``URDF_USE_INERTIA_FROM_FILE`` so pybullet keeps these inertias.

Regenerate the shipped ``urdf/ipc_robot.urdf`` with
``python -m ipc_sim.robot_description config/physical.yaml urdf/ipc_robot.urdf``.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys

from ipc_lmi.contract import CART_JOINT, PENDULUM_JOINT
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import load_physical_params, PhysicalParams

ROBOT_NAME = 'ipc_robot'
WHEEL_JOINTS = ('front_wheel_joint', 'rear_wheel_joint')
ROD_LINK = 'rod'

DEFAULT_TRAVEL_LIMIT = 1.0        # m, the cart's stops at +-1 m on the rail
ROD_STOP_ANGLE = math.pi / 2.0    # rad, a fallen rod rests on the cart's deck

# Visual geometry (m). None of it enters the dynamics except through the masses below.
CART_SIZE = (0.30, 0.20, 0.08)    # length (x), width (y), height (z) of the cart body
WHEEL_RADIUS = 0.04
WHEEL_WIDTH = 0.02
WHEEL_BASE_HALF = 0.11            # axle offset from the cart centre along x
TRACK_HALF = 0.11                 # wheel offset from the cart centre along y
ROD_RADIUS = 0.008
RAIL_SIZE = (0.02, 0.02)          # width (y), height (z) of the rail drawn under the cart

# Colours (r, g, b, a) of the parts; the plant's markers use the same ones.
MATERIALS = {'rail_grey': (0.5, 0.5, 0.5, 1.0), 'cart_blue': (0.2, 0.4, 0.8, 1.0),
             'wheel_black': (0.1, 0.1, 0.1, 1.0), 'rod_orange': (0.9, 0.5, 0.1, 1.0)}

# Each axle (two wheels) carries this fraction of cart_mass, taken out of the cart body.
AXLE_MASS_FRACTION = 0.05
# Upper bound of the joint velocities pybullet allows (it clamps at 100 by default).
MAX_JOINT_VELOCITY = 1000.0


def _inertia_box(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    """Principal inertias (ixx, iyy, izz) of a solid box."""
    a, b, c = size
    return (mass * (b * b + c * c) / 12.0, mass * (a * a + c * c) / 12.0,
            mass * (a * a + b * b) / 12.0)


def _inertial(mass: float, inertia: tuple[float, float, float], z: float = 0.0) -> str:
    ixx, iyy, izz = inertia
    return (f'    <inertial>\n'
            f'      <origin xyz="0 0 {z:.9g}" rpy="0 0 0"/>\n'
            f'      <mass value="{mass:.9g}"/>\n'
            f'      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" '
            f'izz="{izz:.9g}"/>\n'
            f'    </inertial>\n')


def _visual(geometry: str, xyz: str, rpy: str, material: str) -> str:
    return (f'    <visual>\n'
            f'      <origin xyz="{xyz}" rpy="{rpy}"/>\n'
            f'      <geometry>{geometry}</geometry>\n'
            f'      <material name="{material}"/>\n'
            f'    </visual>\n')


def _box(size: tuple[float, ...]) -> str:
    return f'<box size="{size[0]:.9g} {size[1]:.9g} {size[2]:.9g}"/>'


def _cylinder(radius: float, length: float) -> str:
    return f'<cylinder radius="{radius:.9g}" length="{length:.9g}"/>'


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str,
           limit: str = '', mimic: str = '') -> str:
    return (f'  <joint name="{name}" type="{kind}">\n'
            f'    <parent link="{parent}"/>\n'
            f'    <child link="{child}"/>\n'
            f'    <origin xyz="{xyz}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{axis}"/>\n'
            f'{limit}'
            f'    <dynamics damping="0" friction="0"/>\n'
            f'{mimic}'
            f'  </joint>\n')


def axle_mass(params: PhysicalParams) -> float:
    """Mass of one axle with its two wheels (kg), a part of cart_mass."""
    return AXLE_MASS_FRACTION * params.cart_mass


def cart_body_mass(params: PhysicalParams) -> float:
    """Mass of the cart body without the axles (kg), so the cart's total is cart_mass."""
    return params.cart_mass - len(WHEEL_JOINTS) * axle_mass(params)


def rod_inertia_about_com(params: PhysicalParams) -> float:
    """Inertia of the uniform rod about its centre, m (2 l)^2 / 12 (kg m^2)."""
    return params.rod_mass * (2.0 * params.rod_half_length) ** 2 / 12.0


def pivot_height() -> float:
    """Height of the pendulum pivot above the cart's axle line (m): the top of the body."""
    return CART_SIZE[2]


def build_urdf(params: PhysicalParams, travel_limit: float = DEFAULT_TRAVEL_LIMIT) -> str:
    """Return the URDF text of the robot for these physical parameters."""
    if not (math.isfinite(travel_limit) and travel_limit > 0.0):
        raise ConfigError(f'travel limit must be finite and > 0 m, got {travel_limit!r}')
    rod_length = 2.0 * params.rod_half_length
    rod_i = rod_inertia_about_com(params)
    rod_axial = 0.5 * params.rod_mass * ROD_RADIUS ** 2
    wheel_mass = 0.5 * axle_mass(params)
    # A wheel: solid disc about its axle (y); the pair sits at +-TRACK_HALF on the axle.
    wheel_spin = 0.5 * wheel_mass * WHEEL_RADIUS ** 2
    wheel_across = wheel_mass * (3.0 * WHEEL_RADIUS ** 2 + WHEEL_WIDTH ** 2) / 12.0
    axle_inertia = (2.0 * (wheel_across + wheel_mass * TRACK_HALF ** 2), 2.0 * wheel_spin,
                    2.0 * (wheel_across + wheel_mass * TRACK_HALF ** 2))
    body_z = CART_SIZE[2] / 2.0
    rail_z = -WHEEL_RADIUS - RAIL_SIZE[1] / 2.0
    parts = [
        '<?xml version="1.0"?>\n',
        '<!-- Generated by ipc_sim.robot_description from the physical parameters; do not '
        'edit. -->\n',
        f'<robot name="{ROBOT_NAME}">\n',
        *(f'  <material name="{name}"><color rgba="{" ".join(f"{c:g}" for c in rgba)}"/>'
          '</material>\n' for name, rgba in MATERIALS.items()),
        '  <link name="rail">\n',
        _inertial(0.0, (0.0, 0.0, 0.0)),  # the fixed base: pybullet wants an inertial tag
        _visual(_box((2.0 * travel_limit + CART_SIZE[0], *RAIL_SIZE)), f'0 0 {rail_z:.9g}',
                '0 0 0', 'rail_grey'),
        '  </link>\n',
        _joint(CART_JOINT, 'prismatic', 'rail', 'cart', '0 0 0', '1 0 0',
               limit=(f'    <limit lower="{-travel_limit:.9g}" upper="{travel_limit:.9g}" '
                      f'effort="1e6" velocity="{MAX_JOINT_VELOCITY:.9g}"/>\n')),
        '  <link name="cart">\n',
        _inertial(cart_body_mass(params), _inertia_box(cart_body_mass(params), CART_SIZE),
                  body_z),
        _visual(_box(CART_SIZE), f'0 0 {body_z:.9g}', '0 0 0', 'cart_blue'),
        '  </link>\n',
        _joint(PENDULUM_JOINT, 'revolute', 'cart', ROD_LINK, f'0 0 {pivot_height():.9g}',
               '0 1 0',
               limit=(f'    <limit lower="{-ROD_STOP_ANGLE:.9g}" upper="{ROD_STOP_ANGLE:.9g}" '
                      f'effort="1e6" velocity="{MAX_JOINT_VELOCITY:.9g}"/>\n')),
        f'  <link name="{ROD_LINK}">\n',
        _inertial(params.rod_mass, (rod_i, rod_i, rod_axial), params.rod_half_length),
        _visual(_cylinder(ROD_RADIUS, rod_length), f'0 0 {params.rod_half_length:.9g}',
                '0 0 0', 'rod_orange'),
        '  </link>\n',
    ]
    for joint, side in zip(WHEEL_JOINTS, (1.0, -1.0)):
        link = joint.replace('_joint', '_axle')
        parts.append(_joint(
            joint, 'continuous', 'cart', link, f'{side * WHEEL_BASE_HALF:.9g} 0 0', '0 1 0',
            mimic=(f'    <mimic joint="{CART_JOINT}" multiplier="{1.0 / WHEEL_RADIUS:.9g}" '
                   f'offset="0"/>\n')))
        parts.append(f'  <link name="{link}">\n')
        parts.append(_inertial(axle_mass(params), axle_inertia))
        for y in (TRACK_HALF, -TRACK_HALF):
            parts.append(_visual(_cylinder(WHEEL_RADIUS, WHEEL_WIDTH), f'0 {y:.9g} 0',
                                 f'{math.pi / 2.0:.9g} 0 0', 'wheel_black'))
        parts.append('  </link>\n')
    parts.append('</robot>\n')
    return ''.join(parts)


def main(argv: list[str] | None = None) -> int:
    """Write the URDF for a physical parameters file (the shipped one: config/physical.yaml)."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('physical_params', help='YAML file of physical parameters')
    parser.add_argument('output', help='URDF file to write, or - for standard output')
    args = parser.parse_args(argv)
    try:
        text = build_urdf(load_physical_params(args.physical_params))
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    if args.output == '-':
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
