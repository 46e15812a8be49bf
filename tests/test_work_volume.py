"""The work-volume map (rigval map): its first-order pose uncertainty against a Monte Carlo of the same sources
and against the resection's own Cramér-Rao bound, its LED counts against the simulator's visibility, its
identifiability, and its files (a real PDF)."""

import numpy as np
import pytest

from rigval.estimator.pose.pose_covariance import cramer_rao_std
from rigval.metrology.error_sources import error_sources
from rigval.metrology.work_volume import WorkVolume, central_volume, grid_poses, map_work_volume, pose_covariances
from rigval.protocols.builtin import error_simulation
from rigval.protocols import load_spec
from rigval.simulate.scene import make_scene, visible_leds, visible_leds_many


@pytest.fixture(scope="module")
def lab():
    scene = make_scene()
    params = load_spec("error_simulation").parameters
    sources = error_sources(scene.rig, params, np.zeros(len(scene.control_field), int),
                            control_sigma_mm=scene.control_field.sigma)
    return scene, params, sources


def _seen(scene):
    return dict(normals=scene.led_normals, max_view_angle_deg=scene.config.led_max_view_angle_deg,
                max_range_mm=scene.config.max_range_mm)


def test_grid_poses_cover_the_volume_position_major():
    v = WorkVolume((-100.0, 0.0, 1000.0), (100.0, 50.0, 1000.0), (3, 2, 1))
    T, position, yaw = grid_poses(v, 4)
    xyz, index = v.positions()
    assert len(T) == 24 and np.array_equal(position, np.repeat(np.arange(6), 4))
    assert np.allclose(T[:, :3, 3], xyz[position]) and np.allclose(yaw[:4], [0, 90, 180, 270])
    assert np.allclose(xyz[:3, 0], [-100, 0, 100]) and np.allclose(xyz[:, 2], 1000.0)
    # the turns are about the world's vertical: the rig's z axis stays put
    assert np.allclose(T[:, :3, 2], [0, 0, 1])
    with pytest.raises(ValueError, match="below"):
        WorkVolume((0, 0, 0), (-1, 1, 1), (2, 2, 2))


def test_image_noise_part_is_the_resections_cramer_rao_bound(lab):
    """An independent code path: the resection's pose information at the same observations and sigma."""
    scene, params, sources = lab
    v = central_volume(scene.control_field.xyz, (3, 2, 2))
    T, _, _ = grid_poses(v, 3)
    frame, cam, led, _ = visible_leds_many(scene, T)
    _, image = pose_covariances(scene.rig, scene.control_field.xyz, T, frame, cam, led, sources)
    for p in (0, 5, len(T) - 1):
        s = frame == p
        crb = cramer_rao_std(scene.rig, cam[s], scene.control_field.xyz[led[s]], T[p], params["pixel_sigma_px"])
        assert np.allclose(np.sqrt(np.diag(image[p])), crb, rtol=1e-6)


@pytest.mark.slow
def test_the_analytic_std_agrees_with_a_monte_carlo_of_the_same_sources_within_5_percent(lab):
    """At three grid poses, every source together: 3000 trials of the error simulation (truth perturbed, the
    pose resected from a perturbed prior each time) against the first-order covariance, per DOF (a Monte Carlo
    std of 3000 trials is known to 1.3 %)."""
    scene, params, sources = lab
    v = central_volume(scene.control_field.xyz, (4, 4, 2))
    T, _, _ = grid_poses(v, 2)
    n = scene.rig.n_cameras
    everything = dict(img=True, ctl=True, ext=list(range(n)), intr=list(range(n)))
    for p in (0, 13, 30):
        cam, led, uv = visible_leds(scene, T[p])
        total, _ = pose_covariances(scene.rig, scene.control_field.xyz, T[p][None], np.zeros(len(cam), int), cam,
                                    led, sources)
        analytic = np.sqrt(np.diag(total[0]))
        per_obs = error_sources(scene.rig, params, cam, control_sigma_mm=scene.control_field.sigma[led])
        errs = error_simulation._source_trials((scene.rig, cam, scene.control_field.xyz[led], uv, T[p], 3000,
                                                per_obs, everything, np.random.SeedSequence(p)))
        mc = np.nanstd(errs, axis=0, ddof=1)
        assert np.all(np.abs(mc / analytic - 1) < 0.05), (p, mc / analytic)


def test_leds_counted_as_the_simulator_sees_them_and_identifiability(lab):
    scene, params, sources = lab
    v = central_volume(scene.control_field.xyz, (3, 3, 2))
    result = map_work_volume(scene.rig, scene.control_field, v, sources, 4, **_seen(scene))
    T, _, _ = grid_poses(v, 4)
    frame, cam, _, _ = visible_leds_many(scene, T)
    expected = np.zeros((len(T), scene.rig.n_cameras), int)
    np.add.at(expected, (frame, cam), 1)
    got = result.poses[[f"leds_{n}" for n in scene.rig.names]].to_numpy()
    assert np.array_equal(got, expected)
    assert result.poses["identifiable"].all() and np.isfinite(result.poses["std_position_mm"]).all()
    pos = result.positions
    assert len(pos) == 18 and (pos["identifiable_orientations"] == 4).all()
    assert np.allclose(pos["worst_std_position_mm"], result.poses["std_position_mm"].to_numpy().reshape(-1, 4).max(1))
    # a field thinned to four LEDs per camera: still determined (16 points), never identifiable without a prior
    from rigval.geometry.rig import ControlField
    f0 = frame == 0
    keep = np.concatenate([np.flatnonzero(np.isin(np.arange(len(scene.control_field)),
                                                  visible_leds_many(scene, T[:1])[2][cam[f0] == k]))[:4]
                           for k in range(scene.rig.n_cameras)])
    thin = ControlField(scene.control_field.ids[keep], scene.control_field.xyz[keep], scene.control_field.sigma[keep])
    thin_sources = error_sources(scene.rig, params, np.zeros(len(thin), int), control_sigma_mm=thin.sigma)
    sparse = map_work_volume(scene.rig, thin, WorkVolume(tuple(T[0, :3, 3]), tuple(T[0, :3, 3]), (1, 1, 1)),
                             thin_sources, 1, normals=scene.led_normals[keep],
                             max_view_angle_deg=scene.config.led_max_view_angle_deg,
                             max_range_mm=scene.config.max_range_mm)
    row = sparse.poses.iloc[0]
    assert row["leds"] == 4 * scene.rig.n_cameras and np.isfinite(row["std_position_mm"])
    assert not row["identifiable"]


def test_a_rig_file_stating_smaller_covariances_maps_smaller(lab):
    scene, params, sources = lab
    from rigval.geometry.rig import Rig
    rig = scene.rig
    small = Rig(rig.cameras, rig.T_rig_cam, rig.serial, rig.calibration_id,
                {"extrinsic_covariance": {n: np.diag([0.0005**2] * 3 + [0.01**2] * 3).tolist() for n in rig.names}})
    stated = error_sources(small, params, np.zeros(len(scene.control_field), int),
                           control_sigma_mm=scene.control_field.sigma)
    v = central_volume(scene.control_field.xyz, (2, 2, 1))
    a = map_work_volume(rig, scene.control_field, v, sources, 2, **_seen(scene)).poses
    b = map_work_volume(small, scene.control_field, v, stated, 2, **_seen(scene)).poses
    assert (b["std_position_mm"] < a["std_position_mm"]).all()
    assert np.allclose(b["image_std_position_mm"], a["image_std_position_mm"])


@pytest.mark.slow
def test_rigval_map_writes_the_grid_and_a_real_pdf(tmp_path, capsys):
    import json
    from pypdf import PdfReader
    from rigval.cli import main
    from rigval.resources import sample_session_dir
    rig, field = sample_session_dir() / "rig.yaml", sample_session_dir() / "control_field.csv"
    out = tmp_path / "map"
    args = ["map", "--rig", str(rig), "--field", str(field), "--grid", "4", "3", "2", "--orientations", "3",
            "--out", str(out), "--workers", "1", "--json"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["poses"] == 72 and summary["positions"] == 24
    import pandas as pd
    poses = pd.read_csv(out / "map_poses.csv")
    assert len(poses) == 72 and {"std_position_mm", "leds", "identifiable"} <= set(poses.columns)
    text = " ".join(" ".join(p.extract_text() for p in PdfReader(str(out / "map.pdf")).pages).split())
    assert "Work-volume map" in text and "72: " in text and "assumed: protocol default" in text
    # an existing map is kept without --force; a volume upside down is a clear error, nothing written
    assert main(args) == 2
    assert main(["map", "--rig", str(rig), "--field", str(field), "--volume", "0", "0", "0", "-1", "1", "1",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "upper corner" in capsys.readouterr().err and not (tmp_path / "bad").exists()
