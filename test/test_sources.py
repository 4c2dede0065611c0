"""The controller's publisher check: bound, foreign, and not yet named (loop/sources.py)."""
from ipc_control.loop.sources import (
    SourceCheck, UNKNOWN_NAME_GRACE_S, UNKNOWN_NODE_NAME, UNKNOWN_NODE_NAMESPACE)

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
