"""
Check a certified region of attraction by simulation: nonlinear runs from its boundary. No ROS.

A certificate ``{z : z^T P z <= level}``, ``z = [x, xdot, theta, thetadot, u_prev]``, promises
that every run of the loop as it runs (200 Hz, zero-order hold, one sample of delay,
saturation, the controller's latch) started in it recovers. ``boundary_check`` starts
``count`` runs on its boundary (random directions, each scaled onto ``z^T P z = level``; only
points with ``|u_prev| <= v_max``, the commands the loop can have pending), simulates them on
the nonlinear equations (``ipc_sim.batch_loop``: pybullet's integrator, or Runge-Kutta for the
equations themselves) and counts those that do not recover. With a contraction rate it also
measures the certificate's own promise along every run: ``V(z_k) <= rho^k V(z_0)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ipc_control.study.sweep import map_chunks
from ipc_lmi.physical import PhysicalParams
from ipc_sim.batch_loop import BatchPlants, simulate
from ipc_sim.closed_loop import LoopSettings
import numpy as np

CHUNK = 500


@dataclass(frozen=True)
class BoundaryCheck:
    """What the runs from the boundary did."""

    runs: int
    failures: int                  # fell, latched or not recovered at the end
    fell: int
    latched: int
    worst_ratio: float | None      # max_k V(z_k) / (rho^k V(z_0)); <= 1 keeps the promise
    worst_start: list[float]       # the failing start with the largest tilt (or the largest)
    integrator: str


def boundary_points(p: np.ndarray, level: float, count: int, seed: int,
                    u_max: float) -> np.ndarray:
    """Return ``count`` points z (count, 5) on ``z^T P z = level`` with ``|u_prev| <= u_max``."""
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    total = 0
    while total < count:
        directions = rng.standard_normal((2 * count, 5))
        scale = np.sqrt(level / np.einsum('ij,jk,ik->i', directions, p, directions))
        points = directions * scale[:, None]
        points = points[np.abs(points[:, 4]) <= u_max]
        found.append(points)
        total += len(points)
    return np.concatenate(found)[:count]


def boundary_chunk(gain: np.ndarray, params: PhysicalParams, p: np.ndarray,
                   points: np.ndarray, settings: LoopSettings, duration: float,
                   integrator: str, contraction: float | None) -> np.ndarray:
    """Simulate one chunk of starts; rows (recovered, fell, latched, Lyapunov ratio)."""
    out = simulate(gain, BatchPlants.repeat(params, len(points)), points[:, :4], duration,
                   settings, u_prev=points[:, 4], integrator=integrator,
                   lyapunov=None if contraction is None else (p, contraction))
    ratio = np.zeros(len(points)) if out.lyapunov_ratio is None else out.lyapunov_ratio
    return np.column_stack((out.recovered(), out.fell, out.faulted & ~out.fell, ratio))


def boundary_check(gain: np.ndarray, params: PhysicalParams, p: np.ndarray, level: float,
                   count: int, settings: LoopSettings, duration: float, *, seed: int = 0,
                   integrator: str = 'rk4', contraction: float | None = None,
                   workers: int = 1, client: Any = None) -> BoundaryCheck:
    """
    Run ``count`` boundary starts; count failures and measure the contraction promise.

    The starts are cut into fixed chunks of ``CHUNK`` and mapped like the sweep's
    (``workers`` local processes or a Dask ``client``): the same result on any of them.
    """
    points = boundary_points(p, level, count, seed, settings.v_max)
    tasks = [(gain, params, p, points[first:first + CHUNK], settings, duration, integrator,
              contraction) for first in range(0, count, CHUNK)]
    rows = np.concatenate(map_chunks(boundary_chunk, tasks, workers=workers, client=client))
    bad = rows[:, 0] < 0.5
    pool = np.flatnonzero(bad) if bad.any() else np.arange(len(points))
    worst = points[pool[np.argmax(np.abs(points[pool, 2]))]]
    return BoundaryCheck(count, int(np.sum(bad)), int(np.sum(rows[:, 1])),
                         int(np.sum(rows[:, 2])),
                         None if contraction is None else float(np.max(rows[:, 3])),
                         [float(v) for v in worst], integrator)
