"""Stations of a still rig: the frames of each that a protocol can use, or an error naming the station."""

from __future__ import annotations

import pandas as pd

from ..estimator.statuses import ResectionStatus
from ..io.errors import InputError

MIN_FRAMES = 2       # a station's mean and its scatter (n - 1) need two converged frames


def station_frames(poses: pd.DataFrame, station: str, first: int, last: int, session,
                   minimum: int = MIN_FRAMES) -> pd.DataFrame:
    """The converged poses (rows of :func:`rigval.estimator.pose.frames.resect_frames`) of frames ``first``
    to ``last`` of ``session``; fewer than ``minimum`` is an :class:`InputError` on its session.yaml naming
    the station and what became of its frames (never a station dropped or averaged from nothing), with what
    the cameras identified alone say of frames the rig's tracker could not identify.

    Parameters
    ----------
    poses : pandas.DataFrame, the session's frames resected.
    station : str, the station's name.
    first, last : int, its frames.
    session : Session
    minimum : int, the fewest converged frames.

    Returns
    -------
    pandas.DataFrame, the station's converged rows.
    """
    where = (session.path / "session.yaml") if session.path is not None else "session"
    return converged_frames(poses, first, last, where, what=f"station {station}", minimum=minimum,
                            hint=identification_hint(session))


def identification_hint(session) -> str | None:
    """The hints that labelling the session's images left (``rigval detect --label``), as one sentence.

    Parameters
    ----------
    session : Session

    Returns
    -------
    str or None (no hints).
    """
    hints = session_hints(session)
    return "; ".join(h["text"] for h in hints) + "." if hints else None


def session_hints(session) -> list[dict]:
    """What the cameras identified alone said of the frames labelling left in doubt
    (:class:`rigval.estimator.tracking.camera_alone.ExtrinsicHint` as dicts).

    Parameters
    ----------
    session : Session

    Returns
    -------
    list of dict
    """
    return list((session.derived.get("detections") or {}).get("hints") or [])


def converged_frames(poses: pd.DataFrame, first: int, last: int, where, *, what: str, field: str = "stations",
                     minimum: int = MIN_FRAMES, hint: str | None = None) -> pd.DataFrame:
    """The converged poses of frames ``first`` to ``last`` of ``what`` (a station, the session); fewer than
    ``minimum`` is an :class:`InputError` on ``where`` and ``field`` counting what became of each frame.

    Parameters
    ----------
    poses : pandas.DataFrame, the frames resected (``frame``, ``status``).
    first, last : int
    where : the file named in the error.
    what : str, what the frames are, for the error.
    field : str
    minimum : int
    hint : str, optional, added to the error.

    Returns
    -------
    pandas.DataFrame, the converged rows.
    """
    rows = poses[(poses["frame"] >= first) & (poses["frame"] <= last)]
    ok = rows[rows["status"] == ResectionStatus.CONVERGED]
    if len(ok) < minimum:
        n_frames = int(last - first + 1)
        others = rows.loc[rows["status"] != ResectionStatus.CONVERGED, "status"].value_counts()
        fate = ", ".join(f"{n} {s}" for s, n in others.items())
        missing = n_frames - len(rows)
        parts = [f"{len(ok)} of {n_frames} frames converged"] + ([fate] if fate else []) + \
            ([f"{missing} without a labelled spot (not identified)"] if missing else [])
        raise InputError(where, f"{what}: " + "; ".join(parts), field=field,
                         expected=f"at least {minimum} frames of the still rig resected (labels from "
                                  "'rigval detect SESSION --label', which reports each station)", hint=hint)
    return ok
