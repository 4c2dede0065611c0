"""``ros2 topic hz``'s arithmetic and ``ros2 topic echo``'s YAML, without a ROS graph."""
from __future__ import annotations

from ipc_control.cli.ros2_graph import message_to_yaml
from ipc_control.cli.topic_rate import RateWindow
import pytest
from std_msgs.msg import Float64MultiArray, String

PERIOD_NS = 5_000_000   # 200 Hz


def test_a_report_once_a_second_of_receive_time_with_ros2topic_format() -> None:
    rate = RateWindow()
    lines = []
    for i in range(1, 403):   # 2 s of messages, the first at 5 ms
        rate.add(i * PERIOD_NS)
        line = rate.report()
        if line is not None:
            lines.append((i, line))
    # The first report is due 1 s after the second message (10 ms), as in ros2topic.
    assert lines == [
        (202, 'average rate: 200.000\n\tmin: 0.005s max: 0.005s std dev: 0.00000s window: 201'),
        (402, 'average rate: 200.000\n\tmin: 0.005s max: 0.005s std dev: 0.00000s window: 401')]


def test_the_window_keeps_the_last_intervals_and_a_clock_reset_restarts() -> None:
    rate = RateWindow(window=3)
    for t in (10, 20, 30, 40, 60):
        rate.add(t * PERIOD_NS)
    assert list(rate._times) == [10 * PERIOD_NS, 10 * PERIOD_NS, 20 * PERIOD_NS]
    rate.add(5 * PERIOD_NS)   # earlier than the first: ros2topic starts over
    assert not rate._times
    with pytest.raises(ValueError):
        RateWindow(window=0)


def test_echo_yaml_is_rosidl_runtime_py_s_block_style_with_truncation() -> None:
    msg = Float64MultiArray(data=[float(i) for i in range(130)])
    text = message_to_yaml(msg)
    assert text.startswith('layout:\n  dim: []\n  data_offset: 0\ndata:\n- 0.0\n- 1.0\n')
    assert text.endswith("- 127.0\n- '...'\n")
    assert message_to_yaml(msg, truncate=None).endswith('- 129.0\n')
    long = String(data='x' * 200)
    assert message_to_yaml(long) == f"data: {'x' * 128}...\n"
