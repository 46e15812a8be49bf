"""Dynamic measurement: track the rig frame by frame (paper section 3.5).

Each frame: predict the pose from the previous ones (:mod:`.prediction`), project the
LEDs with it (the predicted image), match real spots to predicted points by the
mutual ratio test (:mod:`.correspondence`), and resect with the matches. The first
frame, and any frame after a loss, is acquired instead: from labelled spots (the resection
then needs no prior), or from a coarse prior pose with a matching gate that widens until the
match is consistent, and, when that fails, by a search over rotation hypotheses within the
prior's tolerance. After a loss the prior is the motion seen before it, extrapolated to the
frame's time; the search also covers the rig having stopped or turned back, over an angle that
grows with the time lost. Every acquired or tracked pose verifies itself before it is accepted:
a converged robust resection, matches in two cameras or more, and most of the LEDs the pose
predicts in the images matched (``min_coverage``); a frame that fails is reported lost, never
given a wrong pose.

The tracker streams: it takes frames one at a time from any iterable and keeps only
the few previous poses, so memory does not grow with the length of the input; the
per-frame records go into fixed-size numeric blocks (:mod:`.records`). Its input is :mod:`.frame_input`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...compiled import kernel_array
from ...config import ConfigMixin
from ...geometry.rig import ControlField, Rig
from ...geometry.se3 import screw_extrapolation, se3_log
from ...geometry.transforms import invert_transform, matrix_to_quaternion, rotvec_to_matrix
from ...io.point_files import POSE_COV_INDEX
from .acquisition import AcquisitionConfig, base_hypotheses, bases, false_acceptance, field_index
from .correspondence import DEFAULT_RATIO, match_by_group, predicted_image
from .frame_input import FrameInput, frames_from_detections, group_frames  # noqa: F401  (imported from here)
from .records import FrameRecord, TrackResult, _Records, covariance_from_row  # noqa: F401
from .prediction import MODELS, predict_pose
from ..pose.resection import LOSS_CHOICES, ResectionOptions, ResectionResult, resect
from ..pose.pose_covariance import spot_observation_sigma
from ..image.spots import camera_spot_configs, extract_spots, extract_spots_roi
from ..pose.losses import Loss
from ..statuses import (STATUSES, STATUS_INITIALIZED, STATUS_LOST, STATUS_REINITIALIZED,  # noqa: F401
                       STATUS_TRACKED)


@dataclass
class TrackerConfig(ConfigMixin):
    """Parameters of the tracker (px, s)."""

    motion_model: str = "constant_velocity"
    ratio: float = DEFAULT_RATIO
    gate_px: float | None = None          # optional distance gate while tracking (paper: none)
    acquire_gates_px: tuple = (30.0, 60.0, 120.0, 240.0, 480.0)
    acquire_tolerance_deg: float = 5.0     # how far from the prior the first acquisition searches
    acquire_tolerance_mm: float = 100.0
    search_step_deg: float = 2.5           # finest spacing of the search's rotation hypotheses
    max_rate_deg_s: float = 60.0           # fastest turn while unseen, when no motion was seen before a loss
    max_search_deg: float = 30.0           # widest search radius
    min_coverage: float = 0.5              # an accepted pose matches at least this share of the LEDs it predicts
    sigma_px: float | None = None          # image sigma for the weights; None: unit weights
    spot_weights: bool | None = None       # with no sigma_px: each spot's own uncertainty (spot_observation_sigma)
    loss: str = Loss.ROBUST                # see rigval.estimator.pose.resection.resect
    loss_scale: float = 3.0
    outlier_px: float = 6.0                # pairs with a larger residual after resection are dropped
    min_matches: int = 6
    max_rms_px: float = 4.0                # a pose whose residual RMS exceeds this is not accepted
    use_labels: bool = False               # labelled mode: match by LED id when spots carry one
    history: int = 3                       # previous poses kept for prediction
    roi_half_size: int = 12                # ROI windows around predicted spots (image input)
    acquire_unaided: bool = True           # with no pose to start from: hypotheses from the field alone
    unaided_every: int = 10                # while lost after tracking: tried on every 10th lost frame (it costs
                                           # about a second a frame that cannot be identified)
    # before the first pose: tried on each of the first frames, then after gaps that double with each failure
    # (at most unaided_max_gap frames), and no more after max_unaided_without_pose failures: a session that
    # cannot be identified (only spurious spots, a rig file far off) ends in a bounded time, its count reported
    unaided_max_gap: int = 64
    max_unaided_without_pose: int = 12

    def __post_init__(self):
        if self.motion_model not in MODELS:
            raise ValueError(f"motion_model {self.motion_model!r}; expected one of {MODELS}")
        if self.loss not in LOSS_CHOICES:
            raise ValueError(f"loss {self.loss!r}; expected one of {list(LOSS_CHOICES)}")


class Tracker:
    """Frame-by-frame rig tracking with motion prediction and mutual-nearest matching.

    Parameters
    ----------
    rig, field : nominal geometry.
    config : TrackerConfig
    prior_pose : (4, 4) coarse ``T_world_rig`` for the first acquisition, optional; the rig is
        within ``config.acquire_tolerance_deg`` / ``_mm`` of it. It only narrows the search: where
        the search around it (or around the last pose, after a loss) finds nothing, the frame is
        acquired from the control field's geometry alone (:mod:`.acquisition`, when
        ``config.acquire_unaided``).
    acquisition : parameters of that unaided acquisition (work volume, ranges, bases).
    """

    def __init__(self, rig: Rig, field: ControlField, config: TrackerConfig | None = None,
                 prior_pose: np.ndarray | None = None, acquisition: AcquisitionConfig | None = None):
        self.rig, self.field = rig, field
        self.cfg = config or TrackerConfig()
        self.acquisition = acquisition or AcquisitionConfig()
        self.prior_pose = prior_pose
        self.times: list = []            # the last tracked poses and their times (kept through a loss)
        self.poses: list = []
        self.lost = False
        self.last_after_loss = False     # the last pose was acquired after a loss
        self.ever_tracked = False
        self.frames_lost = 0             # frames lost since the last accepted pose
        self.frames_seen = 0
        self.unaided_failures = 0        # unaided searches that found nothing before the first pose
        self._next_unaided = 0           # the frame (count) of the next one
        self.records = _Records(rig.n_cameras)
        self._id_lookup = {k: i for i, k in enumerate(field.ids.tolist())}
        self._pairs = None
        self._spot_configs = camera_spot_configs(rig)
        self._uv_sigma, self._uv_known = None, None   # the current frame's spot sigmas, when weighed by them
        self.accepted_pairs = (np.zeros(0, int), np.zeros(0, int))
        # the resection's options, with a consensus start only where there is no prior (made once: a
        # dataclass replaced for every frame cost 8 us of its 190)
        self._resection = {consensus: ResectionOptions(loss=self.cfg.loss, loss_scale=self.cfg.loss_scale,
                                                       consensus=consensus) for consensus in (False, True)}

    # -- geometry helpers -------------------------------------------------------------
    def predicted_image(self, T_world_rig: np.ndarray, margin_px: float = -20.0):
        """Visible LED projections: camera index (q,), LED index (q,), uv (q, 2)."""
        return predicted_image(self.rig, self.field.xyz, T_world_rig, margin_px)

    def _match(self, T_pred, cam_idx, uv, gate, ratio=None, remember=True):
        """Matches of all cameras: (spot rows, LED indices). The first matching of a frame is
        remembered as its correspondence result (the paper's mismatch count looks at it)."""
        pc, pl, puv = self.predicted_image(T_pred)
        rows, cols, _ = match_by_group(kernel_array(uv), kernel_array(cam_idx, np.int64), puv, pc,
                                       self.rig.n_cameras, float(self.cfg.ratio if ratio is None else ratio),
                                       np.inf if gate is None else float(gate))
        rows, leds = rows.astype(int), pl[cols].astype(int)
        if remember and self._pairs is None:
            self._pairs = (rows, leds)
        return rows, leds

    def _verified(self, res: ResectionResult, cam_idx, rows) -> bool:
        """A pose verifies itself: matches in two cameras or more (where two see LEDs) and at least
        ``min_coverage`` of the LEDs it predicts well inside the images matched."""
        pc, _, _ = self.predicted_image(res.T_world_rig, margin_px=10.0)
        n_cam = self.rig.n_cameras
        seen = np.count_nonzero(np.bincount(pc, minlength=n_cam))
        matched = np.count_nonzero(np.bincount(cam_idx[rows], minlength=n_cam))
        return matched >= min(2, seen) and rows.size >= self.cfg.min_coverage * pc.size

    def _solve(self, prior, cam_idx, uv, rows, leds, verify: bool = True):
        """Resect with the pairs, drop pairs with large residuals, re-solve; verify (see :meth:`_verified`)."""
        cfg = self.cfg
        for _ in range(3):
            if rows.size < cfg.min_matches:
                return None, rows, leds
            sig, known = cfg.sigma_px, None
            if sig is None and self._uv_sigma is not None:
                sig, known = self._uv_sigma[rows], self._uv_known
            res = resect(self.rig, cam_idx[rows], uv[rows], self.field.xyz[leds], prior,
                         sigma_px=sig, variance_known=known, options=self._resection[prior is None])
            if not res.ok:
                return None, rows, leds
            r = res.residuals_px                # each residual's length, as np.linalg.norm(r, axis=1) computes it
            bad = ~(np.sqrt(np.add.reduce(r * r, axis=1)) <= cfg.outlier_px)   # NaN: not usable
            if not bad.any():
                break
            rows, leds, prior = rows[~bad], leds[~bad], res.T_world_rig
        else:
            return None, rows, leds
        if rows.size < cfg.min_matches:
            return None, rows, leds
        if res.rms_px > cfg.max_rms_px or (verify and not self._verified(res, cam_idx, rows)):
            return None, rows, leds
        return res, rows, leds

    def _labelled(self, cam_idx, uv, led_id):
        if led_id is None:
            return None
        has = np.flatnonzero(led_id != "")
        if has.size < self.cfg.min_matches:
            return None
        leds = np.array([self._id_lookup.get(k, -1) for k in led_id[has]])
        ok = leds >= 0
        rows, leds = has[ok], leds[ok]
        return self._solve(None, cam_idx, uv, rows, leds)

    def _acquire(self, prior, cam_idx, uv):
        """Widening-gate search from a coarse prior until the match is consistent."""
        for gate in self.cfg.acquire_gates_px:
            rows, leds = self._match(prior, cam_idx, uv, gate)
            res, rows, leds = self._solve(prior, cam_idx, uv, rows, leds, verify=False)
            if res is None:
                continue
            # consistency: matching again from the solved pose must give a pose that verifies itself
            rows2, leds2 = self._match(res.T_world_rig, cam_idx, uv, self.cfg.acquire_gates_px[0])
            res2, rows2, leds2 = self._solve(res.T_world_rig, cam_idx, uv, rows2, leds2)
            if res2 is not None:
                return res2, rows2, leds2
        return None, np.zeros(0, int), np.zeros(0, int)

    def _support(self, T, cam_idx, uv, gate_px: float) -> int:
        """How many spots have a predicted LED within ``gate_px`` (mutual nearest): a cheap score."""
        rows, _ = self._match(T, cam_idx, uv, gate_px, ratio=1.0, remember=False)
        return rows.size

    @staticmethod
    def _ball(radius_deg: float, radius_mm: float, step_deg: float):
        """Offsets (rotation vector rad, translation mm) on a grid filling the tolerance ball."""
        n = int(np.floor(radius_deg / step_deg))
        g = np.arange(-n, n + 1) * step_deg
        rot = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        rot = np.radians(rot[np.linalg.norm(rot, axis=1) <= radius_deg + 1e-9])
        # the widening gate covers about 100 mm; a wider tolerance adds translation hypotheses
        m = int(np.floor(radius_mm / 100.0))
        h = np.arange(-m, m + 1) * 100.0
        tra = np.stack(np.meshgrid(h, h, h, indexing="ij"), -1).reshape(-1, 3)
        tra = tra[np.linalg.norm(tra, axis=1) <= radius_mm + 1e-9]
        return [(r, t) for t in tra for r in rot]

    def _search(self, centres, radius_deg, radius_mm, cam_idx, uv, keep: int = 3):
        """Acquisition from the first centre poses, then from the best-supported hypotheses of a grid
        filling the ball of ``radius_deg`` around the best centres; the first pose that verifies
        itself wins. The grid is at most 13 steps across (about 1000 rotations), its support gate as
        wide as the image motion of half a step."""
        for T in centres[:2]:
            res, rows, leds = self._acquire(T, cam_idx, uv)
            if res is not None:
                return res, rows, leds
        step = max(self.cfg.search_step_deg, radius_deg / 6.0)
        focal = max(max(c.fx, c.fy) for c in self.rig.cameras)
        gate = max(30.0, 0.75 * focal * np.radians(step))
        scored = sorted(((self._support(T, cam_idx, uv, gate), i) for i, T in enumerate(centres)), reverse=True)
        hyps = []
        for _, i in scored[:keep]:
            for rvec, dt in self._ball(radius_deg, radius_mm, step):
                T = centres[i].copy()
                T[:3, :3] = rotvec_to_matrix(rvec) @ T[:3, :3]
                T[:3, 3] = T[:3, 3] + dt
                hyps.append(T)
        scored = sorted(((self._support(T, cam_idx, uv, gate), i) for i, T in enumerate(hyps)), reverse=True)
        for support, i in scored[:keep]:
            if support < self.cfg.min_matches:
                break
            res, rows, leds = self._acquire(hyps[i], cam_idx, uv)
            if res is not None:
                return res, rows, leds
        return None, np.zeros(0, int), np.zeros(0, int)

    def _acquire_unaided(self, cam_idx, uv):
        """Acquisition from the control field's geometry alone (:mod:`.acquisition`): base hypotheses,
        each verified by :meth:`_acquire`, then accepted only below the false-acceptance bound."""
        acq = self.acquisition
        index = field_index(self.field, acq)
        tried = 0
        for k, base, check in bases(self.rig, cam_idx, uv, acq):
            hyps, n = base_hypotheses(self.rig, self.field, k, uv[base], uv[check], acq, index)
            tried += n
            for T in hyps:
                res, rows, leds = self._acquire(T, cam_idx, uv)
                if res is None:
                    continue
                pc, _, _ = self.predicted_image(res.T_world_rig, margin_px=10.0)
                bound = false_acceptance(self.rig, cam_idx, max(pc.size, rows.size), rows.size, self.cfg.outlier_px,
                                         tried)
                if bound <= acq.max_false_acceptance:
                    return res, rows, leds
        return None, np.zeros(0, int), np.zeros(0, int)

    def _recovery(self, t: float):
        """Where the rig may be at time ``t`` after a loss, as (centre poses, search radius deg).

        With the motion seen before the loss: that motion continued, stopped or turned back,
        sampled so that neighbours differ by at most the search step, each within the acquisition
        tolerance. With one pose only: that pose, within a radius that grows at ``max_rate_deg_s``
        with the time lost (up to ``max_search_deg``).
        """
        cfg = self.cfg
        T_last, lost_s = self.poses[-1], t - self.times[-1]
        if len(self.poses) < 2 or cfg.motion_model == "none" or not self.times[-1] > self.times[-2] or \
                self.last_after_loss:     # the motion across a loss is not the motion now (a stop, a reversal)
            return [T_last], min(cfg.max_search_deg, cfg.acquire_tolerance_deg + cfg.max_rate_deg_s * lost_s)
        steps = lost_s / (self.times[-1] - self.times[-2])      # the last motion, in steps of its own length
        angle = np.degrees(np.linalg.norm(se3_log(T_last @ invert_transform(self.poses[-2]))[:3])) * steps
        n = int(min(200, np.ceil(angle / cfg.search_step_deg)))
        alphas = [1.0, 0.0] + [a for a in np.linspace(-1.0, 1.0, 2 * n + 1) if a not in (0.0, 1.0)]
        return [screw_extrapolation(self.poses[-2], T_last, steps * a) for a in alphas], cfg.acquire_tolerance_deg

    # -- the frame loop ---------------------------------------------------------------
    def _spots(self, fi: FrameInput, T_pred):
        """(camera index, uv, led_id, true_led_id, uv_sigma) of a frame; images go through spot extraction
        (each camera with its sensor model, :func:`camera_spot_configs`)."""
        if fi.images is None:
            return fi.camera_index, fi.uv, fi.led_id, fi.true_led_id, fi.uv_sigma
        cams, uvs, sigs = [], [], []
        if T_pred is not None:
            pc, _, puv = self.predicted_image(T_pred)
        for k, img in fi.images.items():
            if T_pred is None:
                s = extract_spots(img, self._spot_configs[k])
            else:
                s = extract_spots_roi(img, puv[pc == k], self.cfg.roi_half_size, self._spot_configs[k])
            s = s.select(s.accepted)
            # overlapping windows find a spot twice
            _, first = np.unique(np.round(s.uv, 3), axis=0, return_index=True)
            cams.append(np.full(first.size, k))
            uvs.append(s.uv[first])
            sigs.append(np.sqrt(0.5 * np.sum(s.uv_sigma[first] ** 2, axis=1)))
        return (np.concatenate(cams).astype(int), np.concatenate(uvs).reshape(-1, 2), None, None,
                np.concatenate(sigs))

    def step(self, fi: FrameInput) -> FrameRecord:
        """Process one frame; returns its record (also kept for :meth:`result`)."""
        cfg = self.cfg
        T_pred = predict_pose(self.times, self.poses, fi.time_s, cfg.motion_model) if self.poses else None
        # images: ROI extraction around the predicted spots once the prediction knows the motion,
        # full frames to acquire
        informed = not self.lost and len(self.poses) >= (1 if cfg.motion_model == "none" else 2)
        cam_idx, uv, led_id, truth, uv_sigma = self._spots(fi, T_pred if informed else None)
        self._uv_sigma, self._uv_known = spot_observation_sigma(self.rig, cam_idx, uv_sigma, cfg.spot_weights)
        self._pairs = None
        res, rows, leds = None, np.zeros(0, int), np.zeros(0, int)
        tracking = self.poses and not self.lost
        if cfg.use_labels and led_id is not None:
            res, rows, leds = self._labelled(cam_idx, uv, led_id) or (None, rows, leds)
        if res is None and tracking:
            rows, leds = self._match(T_pred, cam_idx, uv, cfg.gate_px)
            res, rows, leds = self._solve(T_pred, cam_idx, uv, rows, leds)
        if res is not None:
            status = STATUS_TRACKED if tracking else (STATUS_REINITIALIZED if self.ever_tracked else STATUS_INITIALIZED)
        elif cam_idx.size >= cfg.min_matches:
            if led_id is not None and not cfg.use_labels:
                res, rows, leds = self._labelled(cam_idx, uv, led_id) or (None, rows, leds)
            if res is None and self.poses:
                centres, radius = self._recovery(fi.time_s)
                res, rows, leds = self._search(centres, radius, cfg.acquire_tolerance_mm, cam_idx, uv)
            elif res is None and self.prior_pose is not None:
                res, rows, leds = self._search([self.prior_pose], cfg.acquire_tolerance_deg,
                                               cfg.acquire_tolerance_mm, cam_idx, uv)
            if res is None and cfg.acquire_unaided and self._unaided_due():
                res, rows, leds = self._acquire_unaided(cam_idx, uv)
                if res is None and not self.poses:
                    self._unaided_failed()
            status = STATUS_LOST if res is None else (STATUS_REINITIALIZED if self.ever_tracked
                                                      else STATUS_INITIALIZED)
        else:
            status = STATUS_LOST
        return self._record(fi, res, rows, leds, status, cam_idx, truth)

    def _unaided_due(self) -> bool:
        """Whether this frame gets an unaided search (see :class:`TrackerConfig`)."""
        if self.poses:
            return self.frames_lost % self.cfg.unaided_every == 0
        return self.unaided_failures < self.cfg.max_unaided_without_pose and self.frames_seen >= self._next_unaided

    def _unaided_failed(self) -> None:
        """An unaided search before the first pose found nothing: the next one waits twice as long."""
        self.unaided_failures += 1
        gap = 1 if self.unaided_failures < 4 else min(2 ** (self.unaided_failures - 3), self.cfg.unaided_max_gap)
        self._next_unaided = self.frames_seen + gap

    @property
    def unaided_exhausted(self) -> bool:
        """No pose was ever found and the unaided searches stopped after ``max_unaided_without_pose``."""
        return not self.ever_tracked and self.unaided_failures >= self.cfg.max_unaided_without_pose

    def _record(self, fi, res: ResectionResult | None, rows, leds, status, cam_idx, truth) -> FrameRecord:
        self.frames_seen += 1
        n_cam = self.rig.n_cameras
        if res is None:                         # nothing was accepted in a lost frame
            rows, leds = np.zeros(0, int), np.zeros(0, int)
        self.accepted_pairs = (rows, leds)      # spot rows of the frame and their LEDs, as accepted
        recs, row = self.records, self.records.next_row()
        i = recs.index
        row[i["frame"]], row[i["time_s"]], row[i["status"]] = fi.frame, fi.time_s, STATUSES.index(status)
        row[i["n_spots"]], row[i["n_matches"]] = cam_idx.size, rows.size
        spots_per_cam = np.bincount(cam_idx, minlength=n_cam)
        match_per_cam = np.bincount(cam_idx[rows], minlength=n_cam) if rows.size else np.zeros(n_cam, int)
        row[recs.matches_per_camera] = match_per_cam
        row[recs.rejected_per_camera] = spots_per_cam - match_per_cam
        pairs = self._pairs if self._pairs is not None else (rows, leds)
        row[i["n_pairs"]] = pairs[0].size
        if truth is not None:
            row[i["n_wrong"]] = np.count_nonzero(truth[pairs[0]] != self.field.ids[pairs[1]])
            row[i["n_wrong_accepted"]] = np.count_nonzero(truth[rows] != self.field.ids[leds])
        if res is not None:
            T = res.T_world_rig
            row[recs.position] = T[:3, 3]
            row[recs.quaternion] = matrix_to_quaternion(T[:3, :3])
            row[recs.std] = res.std
            row[recs.cov] = res.covariance[POSE_COV_INDEX]
            row[i["sigma0"]], row[i["iterations"]] = res.sigma0, res.iterations
            row[i["rms_px"]] = res.rms_px
            self.times.append(fi.time_s)
            self.poses.append(T)
            del self.times[:-self.cfg.history], self.poses[:-self.cfg.history]
            self.ever_tracked = True
            self.last_after_loss = self.lost
            self.lost = False
            self.frames_lost = 0
        else:
            self.lost = True        # the poses before the loss stay: the recovery extrapolates them
            self.frames_lost += 1
        return FrameRecord(row, recs)

    def result(self) -> TrackResult:
        return TrackResult(self.records.frame(self.rig.names), self.cfg.to_dict(), self.unaided_failures,
                           self.unaided_exhausted)


def track(rig: Rig, field: ControlField, frames, config: TrackerConfig | None = None,
          prior_pose: np.ndarray | None = None, progress=None) -> TrackResult:
    """Track a whole sequence of :class:`FrameInput` (any iterable, consumed lazily).

    Parameters
    ----------
    rig, field : the session's rig and LED field (world frame, mm).
    frames : iterable of :class:`FrameInput`, in time order.
    config : TrackerConfig, optional (default: its defaults).
    prior_pose : (4, 4) array, optional, ``T_world_rig`` of the first frame, mm; without it the first frames
        are identified from the images alone.
    progress : optional callable, ``progress(1)`` after each frame.

    Returns
    -------
    TrackResult
    """
    tracker = Tracker(rig, field, config, prior_pose)
    for fi in frames:
        tracker.step(fi)
        if progress is not None:
            progress(1)
    return tracker.result()
