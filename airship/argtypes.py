"""argparse types shared by the ``airship`` subcommands and the SITL and autopilot processes:
bad values name what is wrong."""

from __future__ import annotations

import argparse
import math

MAX_PORT = 65535
"""The largest UDP port."""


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


def bounded(kind: str, low, high=None, *, integer: bool = False, open_low: bool = False,
             open_high: bool = False):
    """argparse type: a finite number (an integer) in low..high (open at either end on
    request), else a message naming the range."""
    if high is None:
        rng = f"{'>' if open_low else '>='} {low:.15g}"
    elif integer:
        rng = f"in {low}..{high}"
    else:
        rng = f"in {'(' if open_low else '['}{low:.15g}, {high:.15g}{')' if open_high else ']'}"

    def parse(text: str):
        try:
            val = int(text) if integer else float(text)
        except ValueError:
            what = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{kind} must be {what}, got {text!r}") from None
        above = low < val if open_low else low <= val
        below = high is None or (val < high if open_high else val <= high)
        if not (above and below and (integer or math.isfinite(val))):  # NaN is neither
            raise argparse.ArgumentTypeError(f"{kind} must be {rng}, got {text!r}")
        return val

    return parse


def integer(kind: str, low: int, high: int | None = None):
    """argparse type: an integer >= ``low`` (and <= ``high``)."""
    return bounded(kind, low, high, integer=True)
