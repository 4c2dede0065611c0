"""The user-space link emulator behind the relay node (pure, deterministic for a seed)."""
from __future__ import annotations

import math

from ipc_lmi.errors import ConfigError
from ipc_lmi.link import LinkEmulator, LinkFaults, REORDER_HOLD_S
import pytest

PERIOD = 0.005
N = 20000
# Binomial standard deviation of a 5 % loss over 20000 messages is 0.15 %; 5 sigma.
RATE_TOLERANCE = 5.0 * math.sqrt(0.05 * 0.95 / N)


def run(faults: LinkFaults, n: int = N) -> tuple[LinkEmulator[int], list[tuple[float, int]]]:
    link: LinkEmulator[int] = LinkEmulator(faults, seed=1)
    out = []
    for k in range(n):
        now = k * PERIOD
        link.push(k, now)
        out += [(now, item) for item in link.pop_due(now)]
    now = n * PERIOD + 1.0
    out += [(now, item) for item in link.pop_due(now)]
    return link, out


def test_a_clean_link_delivers_everything_in_order_at_once() -> None:
    link, out = run(LinkFaults(), 100)
    assert [item for _, item in out] == list(range(100))
    assert all(t == k * PERIOD for t, k in out)
    assert link.counters.delivered == 100 and len(link) == 0


def test_loss_rate_and_delay() -> None:
    link, out = run(LinkFaults(loss=0.05, delay=0.002))
    delivered = [item for _, item in out]
    assert abs(1.0 - len(delivered) / N - 0.05) < RATE_TOLERANCE
    assert link.counters.dropped + link.counters.delivered == N
    assert delivered == sorted(delivered)
    # Popped at the next 5 ms push after the 2 ms delay: every item one period late.
    assert all(math.isclose(t, k * PERIOD + PERIOD) for t, k in out if k < N - 1)


def test_duplicates_and_reordering() -> None:
    link, out = run(LinkFaults(duplicate=0.1, reorder=0.1))
    items = [item for _, item in out]
    assert len(items) == N + link.counters.duplicated
    # Binomial standard deviation of 10 % over 20000 is 0.21 %: 0.01 is about 5 sigma.
    assert abs(link.counters.duplicated / N - 0.1) < 0.01
    overtaken = sum(1 for a, b in zip(items, items[1:]) if b < a)
    assert overtaken > 0.5 * link.counters.reordered
    assert REORDER_HOLD_S >= PERIOD


def test_same_seed_same_faults() -> None:
    assert run(LinkFaults(loss=0.2, jitter=0.01), 500)[1] == run(
        LinkFaults(loss=0.2, jitter=0.01), 500)[1]


@pytest.mark.parametrize('faults', [{'loss': 1.5}, {'loss': -0.1}, {'delay': math.nan},
                                    {'jitter': 11.0}, {'reorder': 'x'}])
def test_bad_faults_are_refused(faults: dict) -> None:
    with pytest.raises(ConfigError):
        LinkFaults(**faults)
