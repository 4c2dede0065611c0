"""
Reading a file named by a user or a remote caller, as untrusted input.

A parameter such as ``gain_file`` can be set by any node on the domain, so the name may be
anything: too long for the OS, a device that never ends (``/dev/zero``), a FIFO that blocks
forever, a directory, ``/etc/passwd``. :func:`read_bounded_text` opens only a regular file of
at most MAX_FILE_BYTES, never blocks on open (``O_NONBLOCK``: a FIFO or device is opened without
waiting, then refused by type), and turns every failure into an UntrustedFileError whose
reason names the problem, never the file's contents (a refusal travels in service responses,
logs and ``/diagnostics``).
"""
from __future__ import annotations

import errno
import os
from pathlib import Path
import stat

from ipc_lmi.errors import ConfigError

# The largest file read (bytes): the project's YAML files are a few kB, and parsing a large
# YAML document holds the node up (1 MB of list entries: 35 s in pure-Python PyYAML on this
# machine; 64 kB with the C parser: 0.3 s).
MAX_FILE_BYTES = 64 << 10
# The longest name accepted before any system call (the OS's PATH_MAX on Linux).
MAX_PATH_CHARS = 4096

_KINDS = ((stat.S_ISDIR, 'a directory'), (stat.S_ISCHR, 'a character device'),
          (stat.S_ISBLK, 'a block device'), (stat.S_ISFIFO, 'a FIFO (named pipe)'),
          (stat.S_ISSOCK, 'a socket'))


class UntrustedFileError(ConfigError):
    """A named file that is not read: the reason names the problem, not the contents."""


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), 'not a regular file')


def _shown(path: str) -> str:
    """Return the name as a refusal shows it: 120 characters at most, escaped."""
    shown = path if len(path) <= 120 else f'{path[:60]}...{path[-40:]} ({len(path)} characters)'
    return shown.encode('unicode_escape').decode('ascii')


def read_bounded_text(path: str | Path, what: str, max_bytes: int = MAX_FILE_BYTES) -> str:
    """
    Return the UTF-8 text of the regular file ``path`` of at most ``max_bytes``.

    Raise UntrustedFileError saying what ``what`` (e.g. 'gain file') is and why it is not
    read: no such file, name too long, permission denied, not a regular file (and which kind),
    too large, not UTF-8 text.
    """
    name = os.fspath(path)
    where = f'{what} {_shown(name)}'
    if not name:
        raise UntrustedFileError(f'{what}: the name is empty')
    if '\0' in name:
        raise UntrustedFileError(f'{where}: the name holds a NUL character')
    if len(name) > MAX_PATH_CHARS:
        raise UntrustedFileError(
            f'{where}: the name is too long (at most {MAX_PATH_CHARS} characters)')
    try:
        before = os.stat(name)
        if not stat.S_ISREG(before.st_mode):
            raise UntrustedFileError(f'{where}: {_kind(before.st_mode)}, not a regular file')
        # O_NONBLOCK: if the name was swapped for a FIFO since the stat, opening it does not
        # wait for a writer; O_NOCTTY: a terminal never becomes the controlling one.
        handle = os.open(name, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except UntrustedFileError:
        raise
    except OSError as err:
        raise UntrustedFileError(f'cannot read {where}: {_reason(err)}') from None
    try:
        opened = os.fstat(handle)
        if not stat.S_ISREG(opened.st_mode):
            raise UntrustedFileError(f'{where}: {_kind(opened.st_mode)}, not a regular file')
        if opened.st_size > max_bytes:
            raise UntrustedFileError(
                f'{where}: {opened.st_size} bytes, larger than the {max_bytes} bytes allowed')
        # A file that reports a small size may still grow (or be a /proc file): read one byte
        # more than allowed to tell.
        data = b''
        while len(data) <= max_bytes:
            chunk = os.read(handle, max_bytes + 1 - len(data))
            if not chunk:
                break
            data += chunk
    except UntrustedFileError:
        raise
    except OSError as err:
        raise UntrustedFileError(f'cannot read {where}: {_reason(err)}') from None
    finally:
        os.close(handle)
    if len(data) > max_bytes:
        raise UntrustedFileError(f'{where}: larger than the {max_bytes} bytes allowed')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as err:
        raise UntrustedFileError(
            f'{where}: not UTF-8 text (byte {err.start} of {len(data)}; a binary file?)'
        ) from None


def _reason(err: OSError) -> str:
    """Return the OS's reason, without the file name it may repeat (ours is shown already)."""
    if err.errno == errno.ENAMETOOLONG:
        return 'the name (or one of its parts) is too long for the file system'
    return err.strerror or type(err).__name__
