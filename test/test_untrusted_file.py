"""File names from parameters are untrusted: refused with a reason, never echoed (issue 21)."""
from __future__ import annotations

import os
from pathlib import Path

from ipc_control.design.gain_file import read_gain_file
from ipc_lmi.bounded_log import clip, MAX_LINE, RateLimitedLog, shape_of
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import read_yaml_file
from ipc_lmi.untrusted_file import MAX_FILE_BYTES, read_bounded_text, UntrustedFileError
import pytest

# Written into every hostile file: no refusal may repeat it.
SECRET = 'SECRET-7f3a9c'


def refusal(path: str | Path) -> str:
    with pytest.raises(ConfigError) as caught:
        read_gain_file(path)
    assert SECRET not in str(caught.value), 'a refusal echoed the file'
    return str(caught.value)


def test_a_small_regular_file_is_read(tmp_path: Path) -> None:
    gain = tmp_path / 'gain.yaml'
    gain.write_text('K: [1.0, 2.0, 3.0, 4.0]\n')
    assert read_gain_file(gain).K.tolist() == [1.0, 2.0, 3.0, 4.0]


@pytest.mark.parametrize('length', [256, 300, 5000])
def test_names_the_os_refuses_are_refused_not_raised(length: int) -> None:
    reason = refusal('g' * length)
    assert 'too long' in reason
    assert len(reason) < MAX_LINE, 'a refusal repeats a long name whole'


def test_a_name_with_a_nul_byte_is_refused() -> None:
    assert 'NUL' in refusal('gain\0.yaml')


@pytest.mark.timeout(30)
def test_special_files_are_refused_without_reading_or_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)      # no writer: opening it for reading would block forever
    assert 'FIFO' in refusal(fifo)
    assert 'character device' in refusal('/dev/zero')    # endless: would fill the memory
    assert 'directory' in refusal(tmp_path)
    assert 'no such file' in refusal(tmp_path / 'absent.yaml').lower()


def test_a_large_file_is_refused_by_size(tmp_path: Path) -> None:
    big = tmp_path / 'big.yaml'
    big.write_text('# ' + SECRET + '\n' + 'x' * MAX_FILE_BYTES)
    assert 'larger than' in refusal(big)


def test_a_file_under_the_limit_but_growing_is_cut_at_the_limit(tmp_path: Path) -> None:
    exact = tmp_path / 'exact.txt'
    exact.write_bytes(b'a' * 10)
    assert read_bounded_text(exact, 'file', max_bytes=10) == 'a' * 10
    with pytest.raises(UntrustedFileError, match='larger than'):
        read_bounded_text(exact, 'file', max_bytes=9)


def test_text_files_that_are_not_gain_files_are_not_echoed(tmp_path: Path) -> None:
    passwd = tmp_path / 'passwd'
    passwd.write_text(f'root:x:0:0:{SECRET}:/root:/bin/bash\nuser:x:1000:1000::/home:/bin/sh\n')
    assert 'expected a mapping' in refusal(passwd)
    key = tmp_path / 'id_rsa'
    key.write_text(f'-----BEGIN OPENSSH PRIVATE KEY-----\n{SECRET}\n: broken: [\n')
    assert 'not valid YAML' in refusal(key) and 'line' in refusal(key)
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text(f'K: [1.0, 2.0, "{SECRET}", 4.0]\n')
    assert 'K[2] is a str' in refusal(wrong)
    long_k = tmp_path / 'long.yaml'
    long_k.write_text('K: [' + ', '.join(['1.0'] * 12000) + ']\n')
    assert 'list of 12000 entries' in refusal(long_k)


def test_binary_files_are_refused(tmp_path: Path) -> None:
    binary = tmp_path / 'binary'
    binary.write_bytes(b'\x7fELF\x02\x01\x01\xff\xfe' + SECRET.encode())
    assert 'not UTF-8' in refusal(binary)


def test_every_yaml_reader_shares_the_checks(tmp_path: Path) -> None:
    with pytest.raises(UntrustedFileError, match='FIFO'):
        fifo = tmp_path / 'fifo'
        os.mkfifo(fifo)
        read_yaml_file(fifo, 'design config')


def test_clip_and_shape_say_size_not_contents() -> None:
    assert clip('a\nb   c') == 'a b c'
    assert len(clip('x' * 10_000)) == MAX_LINE
    assert shape_of([0.0] * 1_000_000) == 'list of 1000000 entries'
    assert shape_of('x' * 5) == 'str of 5 characters'


def test_the_rate_limited_log_logs_one_line_per_cause_per_interval() -> None:
    now = [0.0]
    lines: list[str] = []
    log = RateLimitedLog(lines.append, interval_s=5.0, clock=lambda: now[0])
    assert log('gain', 'refused 1')
    for _ in range(46):
        now[0] += 0.2
        log('gain', 'refused again')
    assert log('state', 'another cause')     # each cause has its own interval
    assert len(lines) == 3                   # at 0 s, at 5.0 s (gain), and the state line
    assert '(24 more like this' in lines[1]
    assert log.held_back('gain') == 21
