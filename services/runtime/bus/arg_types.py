"""argparse types every command shares: a bad value is one line and exit 2 before anything runs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

MAX_SEED = 2**63 - 1  # numpy's seeds are non-negative and fit int64


def finite(lo: float, hi: float, open_lo: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float in [lo, hi] ((lo, hi] when open_lo)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(v) or v > hi or v < lo or (open_lo and v == lo):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number in "
                                             f"{'(' if open_lo else '['}{lo:g}, {hi:g}]")
        return v

    parse.__name__ = "number"  # argparse names the type in its own messages
    return parse


def positive(hi: float) -> Callable[[str], float]:
    """An argparse type: a finite float in (0, hi]."""
    return finite(0.0, hi, open_lo=True)


def integer(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is not in [{lo}, {hi}]")
        return v

    parse.__name__ = "integer"
    return parse


seed = integer(0, MAX_SEED)
