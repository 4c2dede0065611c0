"""The control law, saturation and the atomic gain swap (pure module, no ROS)."""
from __future__ import annotations

import threading

from ipc_control.design.model import PAPER_K
from ipc_control.loop.control_law import compute_command, GainHolder, saturate
from ipc_lmi.errors import GainRejectedError
import numpy as np
import pytest

V_MAX = 10.0


def test_command_is_k_times_state_error() -> None:
    holder = GainHolder(PAPER_K, 'test')
    state = (0.05, -0.1, 0.02, 0.3)
    x_ref = 0.01
    expected = float(PAPER_K @ (np.array(state) - np.array([x_ref, 0.0, 0.0, 0.0])))
    command = compute_command(holder.snapshot(), state, x_ref, V_MAX)
    # The same dot product, perhaps summed in another order: round-off (1e-16).
    assert command.voltage == pytest.approx(expected, rel=1e-12)
    assert not command.saturated
    assert command.gain_version == 0


def test_x_ref_shifts_only_the_cart_position() -> None:
    snapshot = GainHolder([2.0, 3.0, 5.0, 7.0], 'test').snapshot()
    at_ref = compute_command(snapshot, (0.3, 0.0, 0.0, 0.0), 0.3, V_MAX)
    assert at_ref.voltage == 0.0
    moving = compute_command(snapshot, (0.3, 1.0, 0.0, 1.0), 0.3, V_MAX)
    assert moving.voltage == pytest.approx(3.0 + 7.0)


def test_saturation_clips_to_v_max_both_ways() -> None:
    snapshot = GainHolder(PAPER_K, 'test').snapshot()
    high = compute_command(snapshot, (0.0, 0.0, 1.0, 0.0), 0.0, V_MAX)
    low = compute_command(snapshot, (0.0, 0.0, -1.0, 0.0), 0.0, V_MAX)
    assert (high.voltage, low.voltage) == (V_MAX, -V_MAX)
    assert high.saturated and low.saturated
    assert high.unsaturated == pytest.approx(PAPER_K[2])
    assert saturate(3.0, 2.5) == 2.5 and saturate(-3.0, 2.5) == -2.5 and saturate(1.0, 2.5) == 1.0


def test_non_finite_result_commands_zero() -> None:
    snapshot = GainHolder(PAPER_K, 'test').snapshot()
    command = compute_command(snapshot, (float('inf'), 0.0, 0.0, 0.0), 0.0, V_MAX)
    assert command.voltage == 0.0 and command.saturated


def test_swap_increments_version_and_keeps_old_snapshot_intact() -> None:
    holder = GainHolder(PAPER_K, 'file')
    old = holder.snapshot()
    new = holder.swap([1.0, 2.0, 3.0, 4.0], 'topic')
    assert (old.version, new.version) == (0, 1)
    assert old.gain == tuple(PAPER_K.tolist()) and old.source == 'file'
    assert holder.snapshot() is new and new.gain == (1.0, 2.0, 3.0, 4.0)


def test_bad_gain_is_refused_and_the_old_one_kept() -> None:
    holder = GainHolder(PAPER_K, 'file')
    with pytest.raises(GainRejectedError, match='4 entries'):
        holder.swap([1.0, 2.0], 'topic')
    with pytest.raises(GainRejectedError, match='not numeric'):
        holder.swap(['a', 'b', 'c', 'd'], 'topic')
    assert holder.snapshot().version == 0


def test_no_cycle_mixes_two_gains_under_concurrent_swaps() -> None:
    """A loop thread computes while another thread swaps; each command matches one gain."""
    gains = {version: np.full(4, float(version + 1)) for version in range(400)}
    holder = GainHolder(gains[0], 'v0')
    state = (1.0, 1.0, 1.0, 1.0)
    mismatches = []
    done = threading.Event()

    def loop() -> None:
        while not done.is_set():
            snapshot = holder.snapshot()
            command = compute_command(snapshot, state, 0.0, 1e9)
            expected = float(gains[command.gain_version].sum())
            if command.voltage != expected:
                mismatches.append((command.gain_version, command.voltage))

    worker = threading.Thread(target=loop)
    worker.start()
    for version in range(1, 400):
        assert holder.swap(gains[version], f'v{version}').version == version
    done.set()
    worker.join()
    assert mismatches == []
