"""The controller's publisher checks (loop/sources.py): graph names and message numbers."""
from ipc_control.loop.sources import (
    GRAPH_RETRY_S, PublisherSeries, SEQUENCE_UNSUPPORTED, SEQUENCE_WINDOW, SourceCheck,
    UNKNOWN_NAME_GRACE_S, UNKNOWN_NODE_NAME, UNKNOWN_NODE_NAMESPACE, WRITER_BOUND,
    WRITER_FOREIGN, WRITER_UNIDENTIFIED, WriterJudge)

UNNAMED = (UNKNOWN_NODE_NAME, UNKNOWN_NODE_NAMESPACE)


def test_the_bound_node_alone_is_no_foreign_publisher() -> None:
    verdict = SourceCheck('gain_service', '/').check([('gain_service', '/')], 0.0)
    assert verdict.foreign == () and not verdict.undecided


def test_another_node_or_the_bound_name_in_another_namespace_is_foreign() -> None:
    check = SourceCheck('gain_service', '/robot1')
    verdict = check.check([('gain_service', '/robot1'), ('gain_service', '/'),
                           ('rogue', '/robot1')], 0.0)
    assert verdict.foreign == ('/gain_service', '/robot1/rogue') and not verdict.undecided


def test_an_unnamed_publisher_is_undecided_until_the_grace_ends() -> None:
    check = SourceCheck('gain_service', '/')
    assert check.check([UNNAMED], 10.0).undecided
    assert check.check([UNNAMED], 10.0 + 0.5 * UNKNOWN_NAME_GRACE_S).undecided
    late = check.check([UNNAMED], 10.0 + UNKNOWN_NAME_GRACE_S)
    assert not late.undecided and len(late.foreign) == 1 and 'unnamed' in late.foreign[0]


def test_a_name_that_arrives_ends_the_wait_and_a_new_unnamed_one_waits_afresh() -> None:
    check = SourceCheck('gain_service', '/')
    assert check.check([UNNAMED], 0.0).undecided
    named = check.check([('gain_service', '/')], 0.2)
    assert named.foreign == () and not named.undecided
    # The grace counts from when this unnamed publisher was first seen, not the earlier one.
    assert check.check([UNNAMED], 5.0).undecided


def test_a_known_foreign_node_is_reported_even_while_another_is_unnamed() -> None:
    verdict = SourceCheck('plant', '/').check([UNNAMED, ('rogue', '/')], 0.0)
    assert verdict.foreign == ('/rogue',) and verdict.undecided


def feed(series: PublisherSeries, number: int, now: float, valid: bool = True) -> bool:
    """Hand a message to the series as the controller does; True if its state was taken."""
    if series.admits(number, now) and valid:
        series.took(number, now)
        return True
    return False


def test_the_series_takes_one_publishers_numbers_and_drops_anothers() -> None:
    series = PublisherSeries(rebind_after_s=1.0)
    assert all(feed(series, n, 0.001 * k) for k, n in enumerate(range(5000, 5100)))
    assert series.binds == 1
    # A second publisher beside it counts from 1: each of its messages is dropped.
    assert not any(feed(series, n, 0.2) for n in range(1, 50))
    assert series.dropped == 49
    # The plant goes on, with losses in between (best effort): still its series.
    assert feed(series, 5110, 0.21) and feed(series, 5110 + SEQUENCE_WINDOW, 0.22)


def test_an_old_or_repeated_number_is_no_next_message() -> None:
    series = PublisherSeries(rebind_after_s=1.0)
    assert feed(series, 100, 0.0)
    assert not feed(series, 100, 0.01) and not feed(series, 99, 0.02)
    assert not feed(series, 100 + SEQUENCE_WINDOW + 1, 0.03)
    assert series.dropped == 3


def test_a_fast_invalid_flood_running_through_the_window_does_not_carry_the_series() -> None:
    series = PublisherSeries(rebind_after_s=1.0)
    assert feed(series, 2000, 0.0)
    # The flood's count passes the plant's: admitted to the checks, invalid, never taken.
    assert not any(feed(series, n, 0.1, valid=False) for n in range(1, 4000))
    assert feed(series, 2001, 0.105)  # the plant's next state is still the series' next


def test_after_a_silence_the_next_publisher_binds_a_restarted_plant_counts_from_1() -> None:
    series = PublisherSeries(rebind_after_s=1.0)
    assert feed(series, 7000, 0.0)
    assert not feed(series, 1, 0.5)           # within the silence: dropped
    assert feed(series, 1, 1.6) and series.binds == 2
    assert feed(series, 2, 1.61) and not feed(series, 7001, 1.62)


def test_a_middleware_without_numbers_is_not_judged() -> None:
    series = PublisherSeries(rebind_after_s=1.0)
    assert feed(series, SEQUENCE_UNSUPPORTED, 0.0) and feed(series, SEQUENCE_UNSUPPORTED, 0.0)
    assert series.dropped == 0


# ---------------------------------------------------------------- writers by GID (issue 21)
PLANT_GID, ROGUE_GID, NEW_GID = b'p' * 16, b'r' * 16, b'n' * 16


class Graph:
    """A graph whose writers a test sets; counts how often it is asked."""

    def __init__(self, *entries: tuple[bytes, str, str]) -> None:
        self.entries = list(entries)
        self.asked = 0

    def __call__(self) -> list[tuple[bytes, str, str]]:
        self.asked += 1
        return list(self.entries)


def test_a_writer_is_judged_by_the_node_the_graph_lists_for_its_gid() -> None:
    graph = Graph((PLANT_GID, 'plant', '/robot1'), (ROGUE_GID, 'rogue', '/robot1'))
    judge = WriterJudge('plant', '/robot1')
    assert judge.judge(PLANT_GID, 0.0, graph) == (WRITER_BOUND, '/robot1/plant')
    assert judge.judge(ROGUE_GID, 0.0, graph) == (WRITER_FOREIGN, '/robot1/rogue')
    assert judge.judge(NEW_GID, 0.0, graph)[0] == WRITER_UNIDENTIFIED
    assert graph.asked == 1  # one query named both; the named verdicts are kept


def test_a_writer_that_left_before_it_was_named_is_never_the_bound_node() -> None:
    graph = Graph((ROGUE_GID, *UNNAMED))
    judge = WriterJudge('gain_service', '/', retry_s=0.0)
    assert judge.judge(ROGUE_GID, 0.0, graph)[0] == WRITER_UNIDENTIFIED
    graph.entries = []  # it left: still unidentified, whenever asked
    assert judge.judge(ROGUE_GID, 5.0, graph)[0] == WRITER_UNIDENTIFIED


def test_an_unnamed_writer_costs_one_graph_query_per_interval() -> None:
    graph = Graph((NEW_GID, *UNNAMED))
    judge = WriterJudge('plant', '/')
    for k in range(1000):  # a flood within one interval
        assert judge.judge(NEW_GID, k * GRAPH_RETRY_S / 2000, graph)[0] == WRITER_UNIDENTIFIED
    assert graph.asked == 1
    graph.entries = [(NEW_GID, 'plant', '/')]
    assert judge.judge(NEW_GID, GRAPH_RETRY_S, graph)[0] == WRITER_BOUND
