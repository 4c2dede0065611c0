"""
argparse ``type=`` converters for every number a command line takes.

A bad number (``--timeout -1``, ``--x-ref nan``) is an argparse error: the usage line, one
sentence, exit status 2, and nothing is run.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
import math


def finite_float(text: str) -> float:
    """Return ``text`` as a finite float (no nan, no inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text!r} must be a finite number')
    return value


def positive_float(text: str) -> float:
    """Return ``text`` as a finite float > 0."""
    value = finite_float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f'{text!r} must be > 0')
    return value


def non_negative_float(text: str) -> float:
    """Return ``text`` as a finite float >= 0."""
    value = finite_float(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f'{text!r} must be >= 0')
    return value


def positive_int(text: str) -> int:
    """Return ``text`` as an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'{text!r} must be >= 1')
    return value


def non_negative_int(text: str) -> int:
    """Return ``text`` as an integer >= 0."""
    return integer_at_least(0)(text)


def integer_at_least(minimum: int) -> Callable[[str], int]:
    """Return a converter of ``text`` to an integer >= ``minimum``."""
    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f'{text!r} must be >= {minimum}')
        return value
    return convert
