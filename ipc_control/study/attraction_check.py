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
from pathlib import Path
import time
from typing import Any, Callable

from ipc_control.design.attraction import certified_ellipsoid
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import PAPER_A, PAPER_B
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import PhysicalParams
from ipc_lmi.task_map import map_chunks
from ipc_sim.batch_loop import BatchPlants, simulate
from ipc_sim.closed_loop import LoopSettings
import numpy as np

CHUNK = 500
# The check of a certificate, as ``make gains`` (cli/attraction.py) and ``make report`` run it:
# at least 10,000 starts on the boundary, 10 s each (every run from the nonlinear certificate's
# boundary is within 5.2 mm and 0.45 mrad of upright after 5 s already: docs/maths.md
# section 9), one seed.
CHECK_RUNS = 10_000
CHECK_SECONDS = 10.0
CHECK_SEED = 0
# The loop the certificates speak about: 200 Hz, zero-order hold, one sample of delay.
CHECK_LOOP = LoopSettings(delay_samples=1)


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
                   workers: int = 1, client: Any = None,
                   progress: Callable[[np.ndarray], None] = lambda rows: None
                   ) -> BoundaryCheck:
    """
    Run ``count`` boundary starts; count failures and measure the contraction promise.

    The starts are cut into fixed chunks of ``CHUNK`` and mapped like the sweep's
    (``workers`` local processes or a Dask ``client``): the same result on any of them.
    ``progress`` gets each chunk's rows as they arrive.
    """
    points = boundary_points(p, level, count, seed, settings.v_max)
    tasks = [(gain, params, p, points[first:first + CHUNK], settings, duration, integrator,
              contraction) for first in range(0, count, CHUNK)]
    rows = np.concatenate(map_chunks(boundary_chunk, tasks, workers=workers, client=client,
                                     progress=progress))
    bad = rows[:, 0] < 0.5
    pool = np.flatnonzero(bad) if bad.any() else np.arange(len(points))
    worst = points[pool[np.argmax(np.abs(points[pool, 2]))]]
    return BoundaryCheck(count, int(np.sum(bad)), int(np.sum(rows[:, 1])),
                         int(np.sum(rows[:, 2])),
                         None if contraction is None else float(np.max(rows[:, 3])),
                         [float(v) for v in worst], integrator)


def linear_certificate(gain: np.ndarray, settings: LoopSettings) -> tuple[float, np.ndarray]:
    """Return the linear certificate's (tilt from rest, P) with level 1 (``design.attraction``)."""
    tilt, s = certified_ellipsoid(PAPER_A, PAPER_B, gain, settings.v_max,
                                  settings.control_rate_hz)
    return tilt, np.linalg.inv(s)


def _counts(check: BoundaryCheck) -> dict[str, Any]:
    return {'failures': check.failures, 'fell': check.fell, 'latched': check.latched}


def check_gain_file(path: Path, label: str, params: PhysicalParams, *,
                    runs: int = CHECK_RUNS, seed: int = CHECK_SEED,
                    duration: float = CHECK_SECONDS, workers: int = 1, client: Any = None,
                    progress: Callable[[np.ndarray], None] = lambda rows: None
                    ) -> dict[str, Any]:
    """
    Rerun now the boundary checks of a gain file's two certificates; return a plain record.

    The record (what the report prints) holds the runs from the boundary of the file's
    nonlinear certificate and from that of its gain's linear certificate, both on the
    nonlinear equations by Runge-Kutta (not pybullet's integrator), ``runs`` starts
    each from ``seed``; ``elapsed_s`` is the wall time of both. ConfigError if the file holds
    no ``region_of_attraction``.
    """
    gain_file = read_gain_file(path)
    region = gain_file.metadata.get('region_of_attraction')
    if not isinstance(region, dict):
        raise ConfigError(f'{label} holds no region_of_attraction (make gains writes it)')
    p, level = np.array(region['P'], dtype=float), float(region['level'])
    contraction = float(region['contraction_per_sample'])
    where = {'workers': workers, 'client': client, 'progress': progress}
    started = time.perf_counter()
    nonlinear = boundary_check(gain_file.K, params, p, level, runs, CHECK_LOOP, duration,
                               seed=seed, integrator='rk4', contraction=contraction, **where)
    linear_tilt, linear_p = linear_certificate(gain_file.K, CHECK_LOOP)
    linear = boundary_check(gain_file.K, params, linear_p, 1.0, runs, CHECK_LOOP, duration,
                            seed=seed, integrator='rk4', **where)
    return {'file': label, 'runs': runs, 'seconds': duration, 'seed': seed,
            'integrator': 'rk4', 'computed': 'in this run',
            'executor': 'Dask' if client is not None else f'{workers} local process(es)',
            'elapsed_s': time.perf_counter() - started,
            'nonlinear': {**_counts(nonlinear), 'max_lyapunov_ratio': nonlinear.worst_ratio},
            'linear': {**_counts(linear), 'tilt_from_rest': linear_tilt,
                       'worst_start': linear.worst_start}}
