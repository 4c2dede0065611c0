"""PollWindow: when a state taken at a deadline came, from its receive stamp (system clock)."""
from __future__ import annotations

from ipc_control.loop.arrival import PollWindow
import pytest

# The system clock reads 1000 s more than the monotonic clock in these tests.
OFFSET_NS = 1_000_000_000_000


def window() -> tuple[PollWindow, list[int]]:
    monotonic = [0]
    return PollWindow(realtime_ns=lambda: monotonic[0] + OFFSET_NS,
                      monotonic_ns=lambda: monotonic[0]), monotonic


def stamp(monotonic_s: float) -> int:
    """Return the system-clock stamp of a message received at ``monotonic_s``."""
    return round(monotonic_s * 1e9) + OFFSET_NS


def test_a_stamp_maps_onto_the_monotonic_clock() -> None:
    polls, monotonic = window()
    monotonic[0] = 10_000_000_000
    polls.begin(10.0)
    polls.begin(10.005)
    assert polls.arrival(stamp(10.0032)) == pytest.approx(10.0032, abs=1e-9)
    assert polls.arrival(stamp(10.0041)) == pytest.approx(10.0041, abs=1e-9)


def test_arrivals_stay_between_the_previous_poll_and_this_one_and_in_order() -> None:
    polls, _ = window()
    polls.begin(20.0)
    polls.begin(20.005)
    # A system clock stepped either way cannot make a state older than the previous poll
    # (it would have been taken then) nor newer than this one.
    assert polls.arrival(stamp(19.0)) == 20.0
    assert polls.arrival(stamp(21.0)) == 20.005
    # Stamps out of order (a clock step between two messages) still give ordered arrivals.
    polls.begin(20.010)
    first = polls.arrival(stamp(20.009))
    assert polls.arrival(stamp(20.006)) == first == pytest.approx(20.009, abs=1e-9)


def test_a_missing_stamp_counts_as_the_poll_time() -> None:
    polls, _ = window()
    polls.begin(5.0)
    assert polls.arrival(0) == 5.0


def test_the_first_poll_has_no_lower_bound_but_its_own_time_above() -> None:
    polls, _ = window()
    polls.begin(7.0)
    assert polls.arrival(stamp(6.9)) == pytest.approx(6.9, abs=1e-9)
    assert polls.arrival(stamp(7.5)) == 7.0


def test_an_arrival_needs_an_open_poll() -> None:
    with pytest.raises(RuntimeError, match='before begin'):
        PollWindow().arrival(1)
