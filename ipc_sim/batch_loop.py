"""
N closed-loop runs of the nonlinear cart-pendulum at once (numpy), the loop as it runs. No ROS.

The same loop as ``ipc_sim.closed_loop`` (which steps pybullet, one run at a time), for a batch
of plants, starts, pushes and state noise, each run its own row:

- every control period the (noisy) state is sampled and ``ipc_lmi.loop_law.cycle_batch`` (the
  controller's law, saturation to ``v_max`` and theta/x latch, in array form) gives the
  command; after ``delay_samples`` periods it is clipped to the supply and held (zero-order
  hold) while the physics advances one period;
- the physics are the equations pybullet integrates for the URDF of ``robot_description``
  (cart of mass M on a frictionless rail, uniform rod of mass m, half-length l pivoted at its
  end, ``J = 4/3 m l^2``, the motor force ``F = alpha V - beta xdot`` recomputed every physics
  step, an optional horizontal push ``f`` at the rod's centre of mass)::

      (M + m) xddot + m l cos(theta) thetaddot = F + m l sin(theta) thetadot^2 + f
      m l cos(theta) xddot + J thetaddot       = m g l sin(theta) + f l cos(theta)

  integrated like pybullet's multibody step (``euler``: semi-implicit Euler at the physics
  rate, velocities first, then positions with the new velocities), or by classic Runge-Kutta
  (``rk4``, the equations' own solution to about 1e-9, for checks that must not lean on the
  integrator pybullet uses);
- the same stops as the plant: the rod on its rest stop or the cart at the rail's end ends a
  run (``fell``), checked at every sample like ``ClosedLoopSimulator``.

``test/test_batch_loop.py`` runs this and pybullet on the same runs and compares states.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

from ipc_lmi.errors import ConfigError
from ipc_lmi.loop_law import cycle_batch
from ipc_lmi.physical import PhysicalParams
from ipc_sim.closed_loop import LoopSettings, RECOVERED_THETA, RECOVERED_X
from ipc_sim.plant.core import FALLEN_ANGLE, LIMIT_TOLERANCE
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT
import numpy as np

INTEGRATORS = ('euler', 'rk4')


@dataclass(frozen=True)
class BatchPlants:
    """The physical parameters of N plants: one array of shape (N,) per field."""

    cart_mass: np.ndarray
    rod_mass: np.ndarray
    rod_half_length: np.ndarray
    motor_alpha: np.ndarray
    motor_beta: np.ndarray
    gravity: np.ndarray

    @classmethod
    def of(cls, params: Sequence[PhysicalParams]) -> BatchPlants:
        """Stack a list of parameter sets, one per run."""
        if not params:
            raise ConfigError('a batch needs at least one plant')
        return cls(**{item.name: np.array([getattr(p, item.name) for p in params], dtype=float)
                      for item in fields(PhysicalParams)})

    @classmethod
    def repeat(cls, params: PhysicalParams, n: int) -> BatchPlants:
        """Return ``n`` copies of one plant."""
        return cls(**{item.name: np.full(n, float(getattr(params, item.name)))
                      for item in fields(PhysicalParams)})

    def __len__(self) -> int:
        return len(self.cart_mass)


@dataclass(frozen=True)
class Pushes:
    """One horizontal force on the rod's centre of mass per run (N), from a physics step on."""

    force: np.ndarray       # N, along +x
    first_step: np.ndarray  # index of the first physics step it acts in (int)
    steps: np.ndarray       # physics steps it lasts (int, 0 = no push)


@dataclass(frozen=True)
class BatchOutcome:
    """What each run did: arrays of shape (N,); ``states``/``voltage`` when recorded."""

    final: np.ndarray          # (N, 4) true state at the last sample (when it stopped, if it fell)
    fell: np.ndarray           # rod on its stop or cart at the rail's end
    faulted: np.ndarray        # the controller's latch commanded 0 V
    peak_theta: np.ndarray     # max |theta| over the samples (rad)
    peak_x: np.ndarray         # max |x| (m)
    peak_voltage: np.ndarray   # max |applied V|
    samples: np.ndarray        # samples taken (the run's length)
    states: np.ndarray | None = None    # (N, n, 4) true states at the samples
    voltage: np.ndarray | None = None   # (N, n) applied voltages
    lyapunov_ratio: np.ndarray | None = None  # max_k V(z_k) / (rho^k V(z_0)), with ``lyapunov``

    def recovered(self, x_ref: float = 0.0, theta_band: float = RECOVERED_THETA,
                  x_band: float = RECOVERED_X) -> np.ndarray:
        """Balanced at the end: not fallen, not latched, upright and near ``x_ref``."""
        return (~self.fell & ~self.faulted & (np.abs(self.final[:, 2]) < theta_band)
                & (np.abs(self.final[:, 0] - x_ref) < x_band))


def _accelerations(plants: BatchPlants, xdot: np.ndarray, theta: np.ndarray,
                   thetadot: np.ndarray, voltage: np.ndarray,
                   push: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (xddot, thetaddot) of the equations of motion (module docstring)."""
    m, l, big_m = plants.rod_mass, plants.rod_half_length, plants.cart_mass
    j = 4.0 / 3.0 * m * l * l
    sin, cos = np.sin(theta), np.cos(theta)
    force = plants.motor_alpha * voltage - plants.motor_beta * xdot
    cart = force + m * l * sin * thetadot * thetadot + push
    rod = m * plants.gravity * l * sin + push * l * cos
    mlc = m * l * cos
    det = j * (big_m + m) - mlc * mlc
    return (j * cart - mlc * rod) / det, ((big_m + m) * rod - mlc * cart) / det


def _euler(plants: BatchPlants, s: np.ndarray, voltage: np.ndarray, push: np.ndarray,
           dt: float) -> np.ndarray:
    xddot, thetaddot = _accelerations(plants, s[1], s[2], s[3], voltage, push)
    xdot = s[1] + dt * xddot
    thetadot = s[3] + dt * thetaddot
    return np.stack((s[0] + dt * xdot, xdot, s[2] + dt * thetadot, thetadot))


def _rk4(plants: BatchPlants, s: np.ndarray, voltage: np.ndarray, push: np.ndarray,
         dt: float) -> np.ndarray:
    def rate(z: np.ndarray) -> np.ndarray:
        xddot, thetaddot = _accelerations(plants, z[1], z[2], z[3], voltage, push)
        return np.stack((z[1], xddot, z[3], thetaddot))

    k1 = rate(s)
    k2 = rate(s + 0.5 * dt * k1)
    k3 = rate(s + 0.5 * dt * k2)
    k4 = rate(s + dt * k3)
    return s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def simulate(gain: Sequence[float] | np.ndarray, plants: BatchPlants, initial: np.ndarray,
             duration: float, settings: LoopSettings = LoopSettings(), *, x_ref: float = 0.0,
             u_prev: np.ndarray | None = None, pushes: Pushes | None = None,
             noise: np.ndarray | None = None, integrator: str = 'euler',
             physics_substeps: int = 1, travel_limit: float = DEFAULT_TRAVEL_LIMIT,
             record: bool = False,
             lyapunov: tuple[np.ndarray, float] | None = None) -> BatchOutcome:
    """
    Run N loops for ``duration`` seconds from ``initial`` (N, 4).

    ``u_prev`` (N,) are the commands already pending at the start, applied over the first
    ``delay_samples`` periods (the loop's state ``[x, u_prev]``; 0 V by default, as in the
    node). ``noise`` (n_samples, 4, N) is added to the sampled state the law sees (the true
    state is what is judged). ``physics_substeps`` divides each physics step further (a
    convergence check of the integrator; 1 is pybullet's rate). ``lyapunov = (P, rho)``
    measures a certificate's promise ``V(z_k) <= rho^k V(z_0)``, ``V(z) = z^T P z``,
    ``z_k = [x_k, u applied over the coming period]``, along every run until it stops.
    """
    if integrator not in INTEGRATORS:
        raise ConfigError(f'integrator must be one of {", ".join(INTEGRATORS)}, got '
                          f'{integrator!r}')
    k = tuple(float(entry) for entry in np.asarray(gain, dtype=float).reshape(4))
    count = len(plants)
    state = np.array(initial, dtype=float).reshape(count, 4).T.copy()  # (4, N): rows contiguous
    n = int(round(duration * settings.control_rate_hz)) + 1
    if noise is not None and noise.shape != (n, 4, count):
        raise ConfigError(f'noise must have shape {(n, 4, count)}, got {noise.shape}')
    step = _euler if integrator == 'euler' else _rk4
    substeps = settings.substeps()
    dt = 1.0 / settings.physics_rate_hz / physics_substeps
    pending = [np.zeros(count) if u_prev is None else np.array(u_prev, dtype=float)
               for _ in range(settings.delay_samples)]
    latched = np.zeros(count, dtype=bool)
    active = np.ones(count, dtype=bool)
    fell = np.zeros(count, dtype=bool)
    zero = np.zeros(count)
    peak_theta, peak_x, peak_v = np.zeros(count), np.zeros(count), np.zeros(count)
    ratio, start_value = np.zeros(count), np.ones(count)
    samples = np.full(count, n)
    states = np.empty((count, n, 4)) if record else None
    volts = np.empty((count, n)) if record else None
    for i in range(n):
        if states is not None:
            states[:, i, :] = state.T
        seen = state if noise is None else state + noise[i]
        command, latched_now = cycle_batch(k, seen.T, x_ref, settings.v_max,
                                           settings.theta_limit, settings.x_limit, latched)
        latched = np.where(active, latched_now, latched)
        if pending:
            pending.append(command)
            command = pending.pop(0)
        applied = np.clip(command, -settings.supply_voltage, settings.supply_voltage)
        if volts is not None:
            volts[:, i] = applied
        if lyapunov is not None:
            z = np.vstack((state, applied))
            value = np.einsum('in,ij,jn->n', z, lyapunov[0], z)
            if i == 0:
                start_value = np.maximum(value, np.finfo(float).tiny)
            ratio = np.where(active, np.maximum(ratio, value / (start_value * lyapunov[1] ** i)),
                             ratio)
        peak_theta = np.where(active, np.maximum(peak_theta, np.abs(state[2])), peak_theta)
        peak_x = np.where(active, np.maximum(peak_x, np.abs(state[0])), peak_x)
        peak_v = np.where(active, np.maximum(peak_v, np.abs(applied)), peak_v)
        stopped = active & ((np.abs(state[2]) >= FALLEN_ANGLE)
                            | (np.abs(state[0]) >= travel_limit - LIMIT_TOLERANCE))
        samples = np.where(stopped, i + 1, samples)
        fell |= stopped
        active &= ~stopped
        if i == n - 1 or not active.any():
            break
        new = state
        for sub in range(substeps * physics_substeps):
            push = zero
            if pushes is not None:
                physics_step = i * substeps + sub // physics_substeps
                on = ((physics_step >= pushes.first_step)
                      & (physics_step < pushes.first_step + pushes.steps))
                push = np.where(on, pushes.force, 0.0)
            new = step(plants, new, applied, push, dt)
        state = np.where(active, new, state)
    if states is not None and volts is not None:
        for run in np.flatnonzero(samples < n):  # after a stop, repeat the last sample
            states[run, samples[run]:] = states[run, samples[run] - 1]
            volts[run, samples[run]:] = volts[run, samples[run] - 1]
    return BatchOutcome(state.T.copy(), fell, latched, peak_theta, peak_x, peak_v,
                        samples, states, volts, None if lyapunov is None else ratio)
