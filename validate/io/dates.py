"""Dates and times as the suite reads and stores them: ISO 8601, in UTC.

A date given by a user (``--date 2027-01-15``, ``--date 2027-01-15T09:30+01:00``) is stored as an
ISO date-time in UTC, to the second, so that stored dates sort as text and compare as times. Older
histories may hold date-only or offset values: :func:`as_utc` reads any mix of them.
"""

from __future__ import annotations

import datetime as dt

import pandas as pd

from .errors import InputError


def now_utc() -> dt.datetime:
    """The present time, UTC, to the second.

    Returns
    -------
    datetime.datetime, aware (UTC), microseconds zero.
    """
    return dt.datetime.now(dt.timezone.utc).replace(microsecond=0)


def parse_when(text: str, where: str, latest: dt.datetime | None = None) -> dt.datetime:
    """A user's ISO date or date-time as an aware UTC date-time (a date alone: its midnight, UTC; no offset:
    UTC). ``latest``: a date after it is refused (a test cannot be dated after it is reported).

    Parameters
    ----------
    text : str, the user's date (``2026-12-24``, ``2026-12-24T10:00:00+01:00``).
    where : str, what gave it (an option's name), for the error.
    latest : datetime, optional, aware: the latest date accepted.

    Returns
    -------
    datetime.datetime, aware (UTC), to the second.

    Raises
    ------
    InputError
        For text that is no ISO date, or a date after ``latest``.
    """
    try:
        when = dt.datetime.fromisoformat(str(text).strip())
    except ValueError:
        raise InputError(where, f"{text!r} is not a date", expected="an ISO date or date-time, e.g. 2027-01-15 "
                                                                    "or 2027-01-15T09:30:00+01:00") from None
    when = when.replace(tzinfo=dt.timezone.utc) if when.tzinfo is None else when.astimezone(dt.timezone.utc)
    if latest is not None and when > latest:
        raise InputError(where, f"{text} is after {latest.isoformat()}", expected="a date that has passed",
                         hint="a run is dated when it was measured; check the date and the computer's clock")
    return when.replace(microsecond=0)


def as_utc(dates) -> pd.Series:
    """ISO dates or date-times (mixed, with or without an offset; naive ones are UTC) as a UTC Series.

    Parameters
    ----------
    dates : iterable of str (or datetimes).

    Returns
    -------
    pandas.Series of datetime64[ns, UTC].
    """
    return pd.to_datetime(pd.Series(list(dates)), utc=True, format="ISO8601")


def in_period(dates, since=None, until=None) -> pd.Series:
    """Which of ``dates`` lie in [since, until]; a date alone as ``until`` includes its whole day.

    Parameters
    ----------
    dates : iterable of ISO dates or date-times (as :func:`as_utc`).
    since, until : str, optional, the period's ends (None: open).

    Returns
    -------
    pandas.Series of bool, one per date.
    """
    t = as_utc(dates)
    keep = pd.Series(True, index=t.index)
    if since is not None:
        keep &= t >= as_utc([since]).iloc[0]
    if until is not None:
        end = as_utc([until]).iloc[0]
        if len(str(until).strip()) == 10:                     # YYYY-MM-DD
            end += pd.Timedelta(days=1) - pd.Timedelta(seconds=1)
        keep &= t <= end
    return keep
