"""
The robot in pybullet: a cart on a rail carrying a pendulum rod, stepped at a fixed rate.

This module owns one physics client (``DIRECT`` by default, ``GUI`` on request) and passes its
id to every pybullet call. The URDF is built from the physical parameters
(``ipc_sim.robot_description``) and loaded with ``URDF_USE_INERTIA_FROM_FILE``; joint damping,
link damping and the default joint motors are switched off, so the only forces are gravity,
the cart force given to ``step`` and an optional force on the rod.

Sign convention (design notes, section 2): state ``[x, xdot, theta, thetadot]``; ``theta = 0``
is upright and ``theta > 0`` tilts the top of the rod toward +x (the revolute joint turns about
+y). A positive cart force accelerates the cart toward +x and makes ``thetaddot`` negative.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import tempfile
from typing import Sequence

from ipc_lmi.contract import CART_JOINT, PENDULUM_JOINT
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import PhysicalParams
from ipc_sim.robot_description import (
    build_urdf, DEFAULT_TRAVEL_LIMIT, WHEEL_JOINTS, WHEEL_RADIUS)
import numpy as np
import pybullet

MIN_PHYSICS_RATE_HZ = 100.0
MAX_PHYSICS_RATE_HZ = 1.0e6
STATE_SIZE = 4


class Robot:
    """One simulated robot in its own pybullet physics client."""

    def __init__(self, params: PhysicalParams, physics_rate_hz: float = 1000.0,
                 gui: bool = False, travel_limit: float = DEFAULT_TRAVEL_LIMIT) -> None:
        if not (math.isfinite(physics_rate_hz)
                and MIN_PHYSICS_RATE_HZ <= physics_rate_hz <= MAX_PHYSICS_RATE_HZ):
            raise ConfigError(
                f'physics rate must be within [{MIN_PHYSICS_RATE_HZ:g}, '
                f'{MAX_PHYSICS_RATE_HZ:g}] Hz, got {physics_rate_hz!r}')
        self.params = params
        self.physics_rate_hz = float(physics_rate_hz)
        self.time_step = 1.0 / self.physics_rate_hz
        self.travel_limit = travel_limit
        self.gui = gui
        urdf = build_urdf(params, travel_limit)
        self.urdf = urdf  # the text loaded: the plant publishes it as robot_description
        if gui and not os.environ.get('DISPLAY'):
            # pybullet's GUI needs X11; without it pybullet ends the whole process.
            raise ConfigError('the pybullet GUI needs a display, and DISPLAY is not set')
        self._client = pybullet.connect(pybullet.GUI if gui else pybullet.DIRECT)
        if self._client < 0:
            raise ConfigError('cannot start pybullet (GUI needs a display)' if gui
                              else 'cannot start pybullet')
        try:
            self._body = self._load(urdf)
            self._joints = self._joint_indices()
            self._configure()
        except BaseException:
            pybullet.disconnect(physicsClientId=self._client)
            raise
        self._cart = self._joints[CART_JOINT]
        self._pendulum = self._joints[PENDULUM_JOINT]
        self._rod = self._pendulum  # a child link has the index of its parent joint
        self._wheels = [self._joints[name] for name in WHEEL_JOINTS]
        self._both = [self._cart, self._pendulum]
        if gui:
            self._add_ground()

    # -- set-up -----------------------------------------------------------------------------
    def _load(self, urdf: str) -> int:
        with tempfile.TemporaryDirectory(prefix='ipc_lmi_urdf_') as folder:
            path = Path(folder) / 'ipc_robot.urdf'
            path.write_text(urdf)
            try:
                return pybullet.loadURDF(
                    str(path), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                    physicsClientId=self._client)
            except pybullet.error as err:
                raise ConfigError(f'pybullet cannot load the robot URDF: {err}') from err

    def _joint_indices(self) -> dict[str, int]:
        count = pybullet.getNumJoints(self._body, physicsClientId=self._client)
        names = {pybullet.getJointInfo(self._body, j, physicsClientId=self._client)[1]
                 .decode(): j for j in range(count)}
        missing = [n for n in (CART_JOINT, PENDULUM_JOINT, *WHEEL_JOINTS) if n not in names]
        if missing:
            raise ConfigError(f'robot URDF lacks joint(s) {", ".join(missing)}')
        return names

    def _configure(self) -> None:
        client = self._client
        pybullet.setGravity(0.0, 0.0, -self.params.gravity, physicsClientId=client)
        pybullet.setTimeStep(self.time_step, physicsClientId=client)
        for joint in self._joints.values():
            # Off with the default velocity motors (they would brake every joint) and with
            # every damping pybullet adds by default: the joints are frictionless.
            pybullet.setJointMotorControl2(self._body, joint, pybullet.VELOCITY_CONTROL,
                                           force=0.0, physicsClientId=client)
            pybullet.changeDynamics(self._body, joint, linearDamping=0.0, angularDamping=0.0,
                                    jointDamping=0.0, physicsClientId=client)
        pybullet.changeDynamics(self._body, -1, linearDamping=0.0, angularDamping=0.0,
                                physicsClientId=client)

    def _add_ground(self) -> None:
        """Draw a floor under the wheels (visual only: it takes part in no contact)."""
        half = self.travel_limit + 1.0
        shape = pybullet.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[half, half, 0.001], rgbaColor=[0.8, 0.8, 0.8, 1.0],
            physicsClientId=self._client)
        pybullet.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape,
                                 basePosition=[0.0, 0.0, -WHEEL_RADIUS - 0.001],
                                 physicsClientId=self._client)
        pybullet.resetDebugVisualizerCamera(1.6, 0.0, -15.0, [0.0, 0.0, 0.3],
                                            physicsClientId=self._client)

    # -- stepping ---------------------------------------------------------------------------
    def cart_velocity(self) -> float:
        """Return xdot (m/s): what the motor's back-EMF term needs before each step."""
        return pybullet.getJointState(self._body, self._cart, physicsClientId=self._client)[1]

    def step(self, cart_force: float, rod_force: float = 0.0) -> None:
        """
        Advance one physics step with a force on the cart and, optionally, on the rod.

        ``cart_force`` (N) acts along the rail; ``rod_force`` (N) acts horizontally along +x
        at the rod's centre of mass. pybullet clears applied forces after each step, so both
        hold for exactly this step.
        """
        client = self._client
        pybullet.setJointMotorControl2(self._body, self._cart, pybullet.TORQUE_CONTROL,
                                       force=cart_force, physicsClientId=client)
        if rod_force:
            # World frame, at the rod's centre of mass as pybullet's cached link transform has
            # it: the moment arm from that centre is 0, so this is a pure horizontal force at
            # the centre of mass. LINK_FRAME would turn the force with that cached transform,
            # which dates from the start of the previous step (angle theta - thetadot dt): a
            # vertical part of about f thetadot dt (docs/maths.md, section 10).
            centre = pybullet.getLinkState(self._body, self._rod, physicsClientId=client)[0]
            pybullet.applyExternalForce(self._body, self._rod, [rod_force, 0.0, 0.0], centre,
                                        pybullet.WORLD_FRAME, physicsClientId=client)
        pybullet.stepSimulation(physicsClientId=client)

    def state(self) -> np.ndarray:
        """Return ``[x, xdot, theta, thetadot]`` (m, m/s, rad, rad/s)."""
        (x, xdot, _, _), (theta, thetadot, _, _) = pybullet.getJointStates(
            self._body, self._both, physicsClientId=self._client)
        return np.array([x, xdot, theta, thetadot])

    def reset(self, state: Sequence[float] | np.ndarray) -> None:
        """Put the robot in ``[x, xdot, theta, thetadot]`` at once (no dynamics)."""
        values = np.asarray(state, dtype=float).reshape(-1)
        if values.shape != (STATE_SIZE,) or not np.all(np.isfinite(values)):
            raise ConfigError(f'a state is 4 finite numbers [x, xdot, theta, thetadot], '
                              f'got {state!r}')
        client = self._client
        pybullet.resetJointState(self._body, self._cart, values[0], values[1],
                                 physicsClientId=client)
        pybullet.resetJointState(self._body, self._pendulum, values[2], values[3],
                                 physicsClientId=client)
        self.sync_wheels(values[0], values[1])

    def sync_wheels(self, x: float, xdot: float) -> None:
        """Set the wheels' angles from the cart's travel (display only, no dynamics)."""
        for wheel in self._wheels:
            pybullet.resetJointState(self._body, wheel, x / WHEEL_RADIUS, xdot / WHEEL_RADIUS,
                                     physicsClientId=self._client)

    def wheel_angles(self) -> list[float]:
        """Return the wheel joint angles (rad)."""
        return [s[0] for s in pybullet.getJointStates(self._body, self._wheels,
                                                      physicsClientId=self._client)]

    def rod_centre_of_mass(self) -> np.ndarray:
        """Return the rod's centre of mass in world coordinates (m), from pybullet."""
        return np.array(pybullet.getLinkState(self._body, self._rod,
                                              physicsClientId=self._client)[0])

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._client >= 0:
            if pybullet.isConnected(physicsClientId=self._client):
                pybullet.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
