"""What the tracker gives: each frame's record written in place into a block of rows, a frame's record
as a mapping, and the track's result (docs/formats.md, track files)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ...io.point_files import POSE_COV_COLUMNS, POSE_ROW, POSE_STD_COLUMNS
from ..statuses import STATUS_LOST, STATUSES


class _Records:
    """Per-frame numeric records in fixed-size blocks (bounded overhead per frame): one row of
    ``cols`` per frame, NaN where a field does not apply (the pose of a lost frame)."""

    COUNTS = ("frame", "status", "n_matches", "n_spots", "n_pairs", "n_wrong", "n_wrong_accepted", "iterations")

    def __init__(self, n_cameras: int, block: int = 4096):
        self.cols = (POSE_ROW + ["status", "n_matches", "n_spots", "rms_px", "sigma0", "n_pairs", "n_wrong",
                                 "n_wrong_accepted", "iterations"]
                     + POSE_STD_COLUMNS + POSE_COV_COLUMNS
                     + [f"n_matches_cam{k}" for k in range(n_cameras)]
                     + [f"n_rejected_cam{k}" for k in range(n_cameras)])
        self.index = {c: i for i, c in enumerate(self.cols)}
        self.counts = frozenset(self.COUNTS) | {c for c in self.cols if c.startswith(("n_matches_cam", "n_rejected_cam"))}
        i = self.index
        self.position = slice(i["x_mm"], i["x_mm"] + 3)
        self.quaternion = slice(i["qx"], i["qx"] + 4)
        self.std = slice(i[POSE_STD_COLUMNS[0]], i[POSE_STD_COLUMNS[0]] + 6)
        self.cov = slice(i[POSE_COV_COLUMNS[0]], i[POSE_COV_COLUMNS[0]] + len(POSE_COV_COLUMNS))
        self.matches_per_camera = slice(i["n_matches_cam0"], i["n_matches_cam0"] + n_cameras)
        self.rejected_per_camera = slice(i["n_rejected_cam0"], i["n_rejected_cam0"] + n_cameras)
        self.block = block
        self.blocks = []
        self.n = 0

    def next_row(self) -> np.ndarray:
        """The next frame's row (all NaN), to be filled in place."""
        if self.n % self.block == 0:
            self.blocks.append(np.full((self.block, len(self.cols)), np.nan))
        row = self.blocks[-1][self.n % self.block]
        self.n += 1
        return row

    def frame(self, camera_names) -> pd.DataFrame:
        data = np.concatenate(self.blocks)[: self.n] if self.blocks else np.zeros((0, len(self.cols)))
        df = pd.DataFrame(data, columns=self.cols)
        df["frame"] = df["frame"].astype(np.int64)
        df["status"] = pd.Categorical.from_codes(df["status"].astype(int), categories=list(STATUSES))
        for k, name in enumerate(camera_names):
            df = df.rename(columns={f"n_matches_cam{k}": f"n_matches_{name}",
                                    f"n_rejected_cam{k}": f"n_rejected_{name}"})
        return df


class FrameRecord(Mapping):
    """One frame's record as :meth:`Tracker.step` returns it: column name -> value, read from the
    frame's row (counts and the status code as int; a field that does not apply is absent)."""

    __slots__ = ("_row", "_records")

    def __init__(self, row: np.ndarray, records: _Records):
        self._row, self._records = row, records

    def __getitem__(self, key):
        v = self._row[self._records.index[key]]
        if v != v:                                  # NaN: not recorded for this frame
            raise KeyError(key)
        return int(v) if key in self._records.counts else float(v)

    def __iter__(self):
        return (c for c, v in zip(self._records.cols, self._row) if v == v)

    def __len__(self) -> int:
        return int(np.count_nonzero(self._row == self._row))


@dataclass
class TrackResult:
    """The tracker's output: one row per frame (see ``docs/formats.md``, track files)."""

    frames: pd.DataFrame
    config: dict = field(default_factory=dict)
    unaided_searches_failed: int = 0     # unaided searches before the first pose that found nothing
    unaided_exhausted: bool = False      # no pose found, and the unaided searches stopped at their bound

    @property
    def mismatched_frames(self) -> int:
        """Frames whose correspondence step paired at least one spot with the wrong LED (the
        paper's Table 3 count; needs synthetic ground truth). In labelled frames it is the
        labels' pairing."""
        return int((self.frames["n_wrong"] > 0).sum())

    @property
    def wrong_pose_frames(self) -> int:
        """Frames whose accepted pose used a wrong pair (what reaches the user)."""
        return int((self.frames["n_wrong_accepted"] > 0).sum())

    @property
    def lost_frames(self) -> int:
        return int((self.frames["status"] == STATUS_LOST).sum())


def covariance_from_row(row) -> np.ndarray:
    """The pose covariance of one track record.

    Parameters
    ----------
    row : mapping (a DataFrame row), with the columns ``cov_ij``, ``i <= j``.

    Returns
    -------
    (6, 6) array, deg and mm, in the order of ``POSE_PARAMETERS``.
    """
    C = np.empty((6, 6))
    for i in range(6):
        for j in range(i, 6):
            C[i, j] = C[j, i] = row[f"cov_{i}{j}"]
    return C
