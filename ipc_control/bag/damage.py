"""
Whether a bag's storage files hold damage that their checks reveal, in one sentence.

Pure (no ROS). MCAP files are checked chunk by chunk (``ipc_control.bag.mcap_check``); a
sqlite3 file has no checksum of its rows (only its header is checked, where it is read).
"""
from __future__ import annotations

from pathlib import Path

from ipc_control.bag.mcap_check import check_mcap

SQLITE_MAGIC = b'SQLite format 3\x00'


def mcap_files(path: Path) -> list[Path]:
    """Return the MCAP storage files of a bag directory, or the file itself."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix == '.mcap' and p.is_file())
    return [path] if path.suffix == '.mcap' else []


def check_storage_files(path: Path) -> str:
    """
    Return what is damaged in a bag's MCAP files ('' when nothing is).

    Chunks whose CRC fails (or that lack one in a file whose other chunks have it), records
    whose lengths cannot be right, a summary that disagrees with the data. A file cut short
    is not damage here (the reader says so and points to ``record recover``). Raises BagError
    for a file that is empty, too short or not MCAP.
    """
    found = [check_mcap(file).summary() for file in mcap_files(path)]
    return '; '.join(text for text in found if text)
