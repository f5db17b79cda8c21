"""The command line's argument types: checked values, or the one-line error argparse prints,
through a real parser as the CLI uses them."""

from __future__ import annotations

import argparse
import math
from datetime import UTC, datetime, timedelta
from zoneinfo import ZoneInfo

import pytest

from pipeline.core.paths import safe_trace_id
from pipeline.interfaces.args import (
    finite_positive,
    positive_int,
    probability_arg,
    safe_name,
    site_time,
    when_arg,
    whole_number,
)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="t", exit_on_error=False)
    p.add_argument("--jobs", type=positive_int)
    p.add_argument("--rounds", type=whole_number(0))
    p.add_argument("--share", type=probability_arg)
    p.add_argument("--speed", type=finite_positive)
    p.add_argument("--when", type=when_arg)
    return p


def test_good_values_parse() -> None:
    got = parser().parse_args(
        ["--jobs", "2", "--rounds", "0", "--share", "1", "--speed", "35.5",
         "--when", "2024-03-06T12:15"]
    )  # fmt: skip
    assert (got.jobs, got.rounds, got.share, got.speed) == (2, 0, 1.0, 35.5)
    assert got.when == datetime(2024, 3, 6, 12, 15)


@pytest.mark.parametrize(
    ("fn", "text", "message"),
    [
        (positive_int, "0", "must be 1 or more, got 0"),
        (positive_int, "1.5", "'1.5' is not a whole number"),
        (whole_number(0), "-1", "must be 0 or more, got -1"),
        (probability_arg, "0", "must be in (0, 1], got 0"),
        (probability_arg, "nan", "must be in (0, 1], got nan"),
        (probability_arg, "x", "'x' is not a number"),
        (finite_positive, "inf", "must be a positive number (finite, > 0), got inf"),
        (finite_positive, "-2", "must be a positive number (finite, > 0), got -2"),
        (when_arg, "noon", "'noon' is not an ISO 8601 local time like 2024-03-06T12:15"),
        (safe_name, "../../evil", "'../../evil' is not a safe name"),
        (safe_name, "..", "'..' is not a safe name"),
        (safe_name, "", "'' is not a safe name"),
        (safe_name, "my site", "'my site' is not a safe name"),
    ],
)
def test_bad_values_get_one_line_naming_the_fault(fn: object, text: str, message: str) -> None:
    assert callable(fn)
    with pytest.raises(argparse.ArgumentTypeError) as err:
        fn(text)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_the_parser_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    p = argparse.ArgumentParser(prog="t")
    p.add_argument("--speed", type=finite_positive)
    with pytest.raises(SystemExit):
        p.parse_args(["--speed", "0"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == "t: error: argument --speed: must be a positive number (finite, > 0), got 0"
    assert math.isfinite(finite_positive("1e300"))


@pytest.mark.parametrize("zone", ["UTC", "America/New_York", "Europe/Madrid", "Asia/Kolkata"])
@pytest.mark.parametrize(
    "text", ["2024-03-06T12:15Z", "2024-03-06T12:15+05:00", "2024-11-03T06:30Z"]
)
def test_an_offset_becomes_the_sites_local_time(text: str, zone: str) -> None:
    when = when_arg(text)
    local = site_time(when, zone)
    assert local.tzinfo is None
    # the same instant: the local time in the site's zone is the instant given
    assert local.replace(tzinfo=ZoneInfo(zone)).astimezone(UTC) == when.astimezone(UTC)


def test_a_naive_time_is_already_local() -> None:
    when = when_arg("2024-03-06T12:15")
    assert site_time(when, "America/New_York") == when
    assert site_time(when_arg("2024-03-06T12:15-05:00"), "America/New_York") == when
    east = site_time(when_arg("2024-03-06T12:15-05:00"), "Europe/Madrid")
    assert east - when == timedelta(hours=6)


def test_a_safe_name_is_what_a_trace_id_may_be() -> None:
    for name in ("depot", "my-site_2.v1", "x" * 80):
        assert safe_name(name) == name == safe_trace_id(name)
