"""Argument types of the command line: each turns text into a checked value or raises the
one-line ArgumentTypeError that argparse prints after the option's name; and ``site_time``,
which turns a parsed time with an offset into the site's local time once the site is known."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from datetime import datetime

from pipeline.core.paths import safe_trace_id

__all__ = [
    "finite_positive",
    "positive_int",
    "probability_arg",
    "safe_name",
    "site_time",
    "when_arg",
    "whole_number",
]


def whole_number(minimum: int) -> Callable[[str], int]:
    """The argument type of a whole number >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"must be {minimum} or more, got {n}")
        return n

    return parse


positive_int = whole_number(1)


def probability_arg(text: str) -> float:
    """A probability in (0, 1]."""
    try:
        p = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (0.0 < p <= 1.0):  # also False for NaN
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return p


def finite_positive(text: str) -> float:
    """A finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"must be a positive number (finite, > 0), got {text}")
    return x


def when_arg(text: str) -> datetime:
    """A time, ISO 8601: the site's local time (2024-03-06T12:15, naive), or an instant with
    its UTC offset (2024-03-06T12:15Z, 2024-03-06T12:15+05:00, aware) that ``site_time``
    converts to the site's local time."""
    try:
        return datetime.fromisoformat(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an ISO 8601 local time like 2024-03-06T12:15 ({exc})"
        ) from None


def site_time(when: datetime, timezone: str) -> datetime:
    """The naive local wall-clock time at a site in IANA zone ``timezone``: ``when`` itself
    when naive (already local), else the same instant on the site's clock."""
    if when.tzinfo is None:
        return when
    from pipeline.model.clock import zone

    return when.astimezone(zone(timezone)).replace(tzinfo=None)


def safe_name(text: str) -> str:
    """A name that may become a file name: 1-80 characters of ``A-Za-z0-9_.-``, not ``.`` or
    ``..`` (the rule of trace ids, pipeline.core.paths)."""
    if safe_trace_id(text) != text:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a safe name: 1-80 characters of A-Z a-z 0-9 _ . - "
            "(no path separators, not . or ..)"
        )
    return text
