"""argparse types shared by the ``airship`` subcommands: bad values name what is wrong."""

from __future__ import annotations

import argparse
import math


def number(kind: str, low: float | None = None, strict: bool = False, allow_inf=False):
    """argparse type: a finite float (or inf) with an optional lower bound."""

    def parse(text: str) -> float:
        try:
            val = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind} must be a number, got {text!r}") from None
        if math.isnan(val) or (math.isinf(val) and not allow_inf):
            raise argparse.ArgumentTypeError(f"{kind} must be finite, got {text!r}")
        if low is not None and (val < low or (strict and val == low)):
            rel = ">" if strict else ">="
            raise argparse.ArgumentTypeError(f"{kind} must be {rel} {low:g}, got {text!r}")
        return val

    return parse


def integer(kind: str, low: int, high: int | None = None):
    """argparse type: an integer >= ``low`` (and <= ``high``)."""

    def parse(text: str) -> int:
        try:
            val = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind} must be an integer, got {text!r}") from None
        if val < low or (high is not None and val > high):
            rng = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"{kind} must be {rng}, got {text!r}")
        return val

    return parse
