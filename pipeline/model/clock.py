"""Time: logs carry UTC; a site's IANA time zone turns it into the local situation features.

Every trace stores true Unix UTC (ns). The situation features that schedules and trees use
(seconds since local midnight, day of week with 0 = Sunday, local year/month/date) come from
the site's zone, so a daylight-saving change inside a dataset keeps schedules on local hours.
Traces written before time zones existed stored naive local time as if it were UTC: reading
them with the zone ``UTC`` gives back exactly the features they had.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pipeline.core.errors import SitcostError

if TYPE_CHECKING:
    import numpy as np

# The zone of traces and worlds that name none (the pre-time-zone convention: naive = UTC).
DEFAULT_ZONE = "UTC"
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


class TimeZoneError(SitcostError):
    """An IANA time zone name that this machine's tz database does not know."""


def zone(name: str) -> ZoneInfo:
    """The ZoneInfo of an IANA name, e.g. ``Europe/Madrid``; raises TimeZoneError."""
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise TimeZoneError(
            f"unknown time zone {name!r} (an IANA name such as Europe/Madrid)"
        ) from exc


def utc_ns(local: datetime, tz: str) -> int:
    """Unix UTC ns of a naive local wall-clock time in zone ``tz``.

    A wall time skipped by a spring-forward change is taken as the instant after the gap
    (02:30 on that day = 03:30 local); a repeated one (autumn) is its first occurrence.
    """
    # fold=0 takes the offset in force before a change: a gap time lands past the gap
    aware = local.replace(tzinfo=zone(tz), fold=0)
    delta = aware.astimezone(UTC) - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta // timedelta(microseconds=1)) * 1000


def local_datetime(t_ns: int, tz: str) -> datetime:
    """The naive local wall-clock time in zone ``tz`` of a Unix UTC ns instant."""
    return _aware(t_ns, tz).replace(tzinfo=None)


def local_iso(t_ns: int, tz: str) -> str:
    """ISO 8601 local time in zone ``tz`` with its UTC offset, to the millisecond."""
    return _aware(t_ns, tz).isoformat(timespec="milliseconds")


def _aware(t_ns: int, tz: str) -> datetime:
    # integer microseconds: a float of ns since 1970 cannot hold every microsecond exactly
    return (_EPOCH + timedelta(microseconds=int(t_ns) // 1000)).astimezone(zone(tz))


def local_fields(t_ns: np.ndarray, tz: str) -> dict[str, np.ndarray]:
    """Local situation fields of Unix UTC ns instants (shape (n,)) in zone ``tz``.

    Returns arrays of shape (n,): ``time_of_day_s`` (int32, s since local midnight),
    ``day_of_week`` (int8, 0 = Sunday as in the paper's tables), ``year``, ``month``, ``date``
    (int16/int8/int8, local calendar date).
    """
    # here, not at the top: a world spec's reader (and the SQL shell) needs only zone()
    import numpy as np
    import polars as pl

    zone(tz)
    s = pl.Series("t", np.asarray(t_ns, dtype=np.int64))
    local = pl.from_epoch(s, time_unit="ns").dt.replace_time_zone("UTC").dt.convert_time_zone(tz)
    frame = pl.DataFrame({"t": local}).select(
        tod=(
            pl.col("t").dt.hour().cast(pl.Int32) * 3600
            + pl.col("t").dt.minute().cast(pl.Int32) * 60
            + pl.col("t").dt.second().cast(pl.Int32)
        ),
        # polars: Monday = 1 .. Sunday = 7
        dow=(pl.col("t").dt.weekday() % 7).cast(pl.Int8),
        year=pl.col("t").dt.year().cast(pl.Int16),
        month=pl.col("t").dt.month().cast(pl.Int8),
        date=pl.col("t").dt.day().cast(pl.Int8),
    )
    return {
        "time_of_day_s": frame["tod"].to_numpy(),
        "day_of_week": frame["dow"].to_numpy(),
        "year": frame["year"].to_numpy(),
        "month": frame["month"].to_numpy(),
        "date": frame["date"].to_numpy(),
    }
