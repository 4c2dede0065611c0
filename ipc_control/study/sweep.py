"""
Monte Carlo on the nonlinear robot: N seeded closed-loop runs of a gain, on one or many cores.

Each run is drawn from its own random stream, ``SeedSequence(seed, spawn_key=(index,))`` (what
``SeedSequence(seed).spawn(n)[index]`` gives, without spawning the others), in a fixed order:
the parameter factors, the initial state, the push, the state noise. A run is therefore the
same whatever the batch it is computed in, and the runs are cut into chunks of
``chunk_size`` consecutive indices that do not depend on the number of workers: every chunk
is the same numpy computation (``ipc_sim.batch_loop``) wherever it runs, and the results are
put back in index order, so 1 worker, K local processes and a Dask cluster give the same bits
(on machines with the same numpy and CPU kind; docs/maths.md, design notes section 5).

The executors (``ipc_lmi.task_map.map_chunks``): ``workers=1`` runs in this
process; ``workers > 1`` a ``concurrent.futures.ProcessPoolExecutor``; a Dask
``distributed.Client`` (``--scheduler``) maps the chunks on a cluster. No ROS.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Sequence

from ipc_control.study.sweep_config import PARAMETERS, SweepConfig
from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.physical import PhysicalParams
from ipc_lmi.task_map import map_chunks
from ipc_sim.batch_loop import BatchPlants, Pushes, simulate
import numpy as np

# Per-run columns of a chunk's result, in this order (see ``run_chunk``).
COLUMNS = ('index', *(f'factor_{name}' for name in PARAMETERS),
           *(f'initial_{name}' for name in STATE_NAMES), 'push_force', 'push_start',
           'recovered', 'fell', 'faulted', 'peak_theta', 'peak_x', 'peak_voltage',
           'final_theta', 'final_x')
WILSON_Z = 1.959963984540054   # two-sided 95 %


@dataclass(frozen=True)
class RunDraws:
    """What the random streams gave runs ``first .. first + n - 1``."""

    factors: np.ndarray        # (n, len(PARAMETERS))
    initial: np.ndarray        # (n, 4)
    push_force: np.ndarray     # (n,) N, 0 = no push
    push_start: np.ndarray     # (n,) s
    noise: np.ndarray | None   # (samples, 4, n) or None without noise


def run_stream(seed: int, index: int) -> np.random.Generator:
    """Return the random stream of run ``index`` of the sweep seeded ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def draw_runs(config: SweepConfig, first: int, count: int) -> RunDraws:
    """Draw runs ``first .. first + count - 1``, each from its own stream, in a fixed order."""
    samples = int(round(config.duration * config.loop.control_rate_hz)) + 1
    sigma = np.array([config.noise.get(name, 0.0) for name in STATE_NAMES])
    factors = np.ones((count, len(PARAMETERS)))
    initial = np.zeros((count, 4))
    force, start = np.zeros(count), np.zeros(count)
    noise = np.zeros((samples, 4, count)) if np.any(sigma > 0.0) else None
    push = config.push
    for row in range(count):
        rng = run_stream(config.seed, first + row)
        for col, name in enumerate(PARAMETERS):
            low, high = config.parameters.get(name, (1.0, 1.0))
            factors[row, col] = rng.uniform(low, high)
        for col, name in enumerate(STATE_NAMES):
            low, high = config.initial_state.get(name, (0.0, 0.0))
            initial[row, col] = rng.uniform(low, high)
        pushed = rng.uniform() < push.probability
        f, t = rng.uniform(*push.force), rng.uniform(*push.start)
        force[row], start[row] = (f, t) if pushed else (0.0, 0.0)
        if noise is not None:
            noise[:, :, row] = rng.standard_normal((samples, 4)) * sigma
    return RunDraws(factors, initial, force, start, noise)


def run_chunk(config: SweepConfig, gain: Sequence[float], params: PhysicalParams, first: int,
              count: int) -> np.ndarray:
    """Simulate runs ``first .. first + count - 1``; return their rows (``COLUMNS``)."""
    draws = draw_runs(config, first, count)
    plants = BatchPlants.of([params.scaled(**dict(zip(PARAMETERS, row)))
                             for row in draws.factors])
    physics = config.loop.physics_rate_hz
    pushes = Pushes(draws.push_force, np.round(draws.push_start * physics).astype(int),
                    np.where(draws.push_force != 0.0,
                             int(round(config.push.duration * physics)), 0))
    out = simulate(gain, plants, draws.initial, config.duration, config.loop,
                   x_ref=config.x_ref, pushes=pushes, noise=draws.noise)
    recovered = out.recovered(config.x_ref, config.theta_band, config.x_band)
    return np.column_stack((
        np.arange(first, first + count), draws.factors, draws.initial, draws.push_force,
        draws.push_start, recovered, out.fell, out.faulted, out.peak_theta, out.peak_x,
        out.peak_voltage, out.final[:, 2], out.final[:, 0]))


def chunks(config: SweepConfig, first: int = 0) -> list[tuple[int, int]]:
    """Return the (first index, count) of every chunk: fixed by the config, not the workers."""
    size = config.chunk_size
    return [(start, min(size, first + config.runs - start))
            for start in range(first, first + config.runs, size)]


def run_sweep(config: SweepConfig, gain: Sequence[float], params: PhysicalParams, *,
              first: int = 0, workers: int = 1, client: Any = None,
              progress: Callable[[int], None] = lambda runs: None) -> np.ndarray:
    """
    Run the sweep; return one row per run (``COLUMNS``) in index order.

    ``client`` (a ``distributed.Client``) maps the chunks on its cluster; otherwise
    ``workers`` local processes (1: this process). ``progress`` is called with the number of
    runs each finished chunk held.
    """
    k = [float(value) for value in gain]
    tasks = [(config, k, params, start, count) for start, count in chunks(config, first)]
    return np.concatenate(map_chunks(run_chunk, tasks, workers=workers, client=client,
                                     progress=lambda rows: progress(len(rows))))


def wilson_interval(successes: int, total: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Return the Wilson score interval of a binomial share (95 % by default)."""
    if total <= 0:
        raise ValueError('the Wilson interval needs at least one trial')
    share = successes / total
    scale = 1.0 + z * z / total
    centre = (share + z * z / (2.0 * total)) / scale
    half = z * math.sqrt(share * (1.0 - share) / total + z * z / (4.0 * total * total)) / scale
    # At 0 or n successes the bound is exactly 0 or 1 (round-off would give 1 - 1e-16).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    return low, 1.0 if successes == total else min(1.0, centre + half)


def worst_runs(rows: np.ndarray, count: int) -> np.ndarray:
    """Return the rows of the ``count`` worst runs: failures first, then the largest tilts."""
    col = {name: i for i, name in enumerate(COLUMNS)}
    # lexsort: last key first; failed (recovered 0) before recovered, then peak |theta| down.
    order = np.lexsort((rows[:, col['index']], -rows[:, col['peak_theta']],
                        rows[:, col['recovered']]))
    return rows[order[:count]]


def column(rows: np.ndarray, name: str) -> np.ndarray:
    """Return one column of the result rows by name."""
    return rows[:, COLUMNS.index(name)]
