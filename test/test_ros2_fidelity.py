"""
The ``ros2`` stand-in prints and exits as the real Jazzy CLI does, for the same calls.

``test/data/ros2cli_real.json`` holds the real CLI's answers (ros2cli 0.32, recorded by hand
with ``test/ros2cli_calls.py``); here the same calls go through ``source env.sh; ros2 ...``
(the stand-in) against the same robot, and each answer must agree once numbers (values,
stamps, rates) are set aside; listings may hold entries a newer node added.
"""
from __future__ import annotations

import json

import pytest
from ros2cli_calls import CALLS, DATA, differences, normalise, record

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def answers(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    return record(CALLS, tmp_path_factory.mktemp('ros2cli') / 'logs', stand_in=True)


def test_the_recorded_real_answers_cover_every_call() -> None:
    recorded = json.loads(DATA.read_text())
    assert set(recorded) == {call.key for call in CALLS}
    for call in CALLS:
        assert recorded[call.key]['command'] == call.command, call.key


@pytest.mark.parametrize('call', CALLS, ids=[call.key for call in CALLS])
def test_stand_in_answers_as_the_real_cli(call, answers) -> None:
    real = json.loads(DATA.read_text())[call.key]
    assert not differences(call, real, answers[call.key]), (
        call.command, differences(call, real, answers[call.key]))


def test_normalise_sets_aside_numbers_only() -> None:
    assert normalise('Double values are: [400.0, 1.0, -2e-05]\nx_ref') == [
        'Double values are: [#, #, #]', 'x_ref']
    assert normalise('average rate: 199.870\n\tmin: 0.004s') == ['average rate: #',
                                                                 '\tmin: #s']
