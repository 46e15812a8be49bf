import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from helpers import build_wheel
from rigval.io import InputError
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM
from rigval.protocols import ProtocolResult, find_protocol_file, load_spec, registry, run_protocol, schemas
from rigval.protocols.base import validate_spec

ROOT = Path(__file__).resolve().parents[1]
QUICK = {  # smaller runs of the bundled files, for test time; the files themselves are not changed
    "static_repeatability": {"scenario": {"capture": {"n_frames": 120, "seed": 2019}}},
    "distance": {"parameters": {"n_lengths": 5, "frames_per_station": 200}},
    "operating_speed": {"parameters": {"angular_velocities_deg_s": [10.0, 50.0], "duration_s": 4.0}},
    "dynamic": {"parameters": {"duration_s": 10.0}},
    "error_simulation": {"parameters": {"trials": 120}},
    "interim_check": {"parameters": {"repeatability_frames": 60, "n_lengths": 3, "frames_per_station": 80}},
}


def spec_of(name, parameters=None, scenario=None, limits=None):
    path = find_protocol_file(name)
    data = yaml.safe_load(path.read_text())
    for key, new in (("parameters", parameters), ("scenario", scenario), ("limits", limits)):
        if new:
            merged = copy.deepcopy(data.get(key) or {})
            for k, v in new.items():
                merged[k] = {**merged.get(k, {}), **v} if isinstance(v, dict) and isinstance(merged.get(k), dict) else v
            data[key] = merged
    return validate_spec(data, schemas()[data["protocol"]], path)


@pytest.fixture(scope="module")
def results():
    return {name: run_protocol(spec_of(name, **QUICK.get(name, {}))) for name in registry()}


#: tables that list what was found wrong: empty when nothing is (every LED lit)
FINDINGS = {"leds_never_seen"}


@pytest.mark.slow
def test_every_protocol_runs_end_to_end_with_all_tables_and_no_missing_numbers(results, tmp_path):
    for name, res in results.items():
        assert res.verdicts and res.tables, name
        for tname, df in res.tables.items():
            assert len(df) > 0 or tname in FINDINGS, (name, tname)
            num = df.select_dtypes("number").drop(columns=[c for c in df if c.startswith("paper_")])
            assert not num.isna().any().any(), (name, tname, num.columns[num.isna().any()].tolist())
        back = ProtocolResult.load(res.save(tmp_path / name))
        assert back.outcome == res.outcome and [v.outcome for v in back.verdicts] == [v.outcome for v in res.verdicts]
        for tname, df in res.tables.items():
            pd.testing.assert_frame_equal(back.tables[tname], df, check_dtype=False, atol=1e-9,
                                          check_categorical=False)


@pytest.mark.slow
def test_default_scenario_is_of_the_order_of_the_papers_tables_1_and_4(results):
    rep = results["static_repeatability"].tables["repeatability"]
    rig = rep[rep["mode"] == "rig"]
    ratio = rig["std"] / rig["paper_rig"]
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio.tolist()
    dyn = results["dynamic"].tables["dof_errors"].dropna(subset=["paper_std"])
    assert len(dyn) == 6
    ratio = dyn["std"] / dyn["paper_std"]
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio.tolist()
    assert abs(results["dynamic"].summary["clock_offset_s"] - 0.02) < 1e-3


@pytest.mark.slow
def test_distance_protocol_passes_and_a_0_05_percent_scale_error_fails_it(results):
    base = results["distance"]
    assert base.outcome == CONFORMS, base.tables["lengths"][["error_mm", "U_mm", "mpe_mm", "outcome"]]
    scaled = run_protocol(spec_of("distance", **QUICK["distance"],
                                  scenario={"capture": {"control_field_scale_ppm": 500.0}}))
    e = scaled.tables["lengths"]
    assert scaled.outcome == DOES_NOT_CONFORM
    # same seed, same noise: the difference is the scale error's effect. A rigid rig in a scaled room
    # does not scale exactly, so the shift is of the order of 0.05 % of L, not exactly it.
    shift = e["error_mm"] - base.tables["lengths"]["error_mm"]
    assert shift.mean() > 0.5 * 5e-4 * e["L_tracker_mm"].mean() and np.all(shift > 0)
    held = base.tables["registration_residuals"]
    assert set(held["set"]) == {"held out", "fit (flatters: these stations chose the transform)"}


def test_an_extrinsic_error_of_one_camera_shows_in_the_single_camera_comparison():
    res = run_protocol(spec_of("static_repeatability", scenario={
        "capture": {"n_frames": 120, "seed": 2019, "extrinsic_error": {"cam1": [0.0, 0.25, 0.0, 0.0, 0.0, 0.0]}}}))
    off = res.tables["camera_vs_rig"]
    rot = off[off["unit"] == "deg"]
    worst = rot.loc[rot["z"].abs().idxmax()]
    assert worst["camera"] == "cam1" and worst["significant"]
    cam1 = [v for v in res.verdicts if v.criterion.startswith("cam1") and v.unit == "deg"]
    assert cam1[0].outcome == DOES_NOT_CONFORM


@pytest.mark.slow
def test_removing_motion_prediction_raises_mismatches_at_high_speed(results):
    t = results["operating_speed"].tables["speed_sweep"].set_index("angular_velocity_deg_s")
    assert t.loc[50.0, "mismatched_without_prediction"] > t.loc[50.0, "mismatched_with_prediction"]
    assert t.loc[10.0, "mismatched_with_prediction"] == 0
    assert "paper_mismatched_without_prediction" in t


@pytest.mark.slow
def test_error_simulation_ranks_sources_and_image_noise_matches_the_cramer_rao_bound(results):
    res = results["error_simulation"]
    src = res.tables["sources"]
    img = src[src["source"] == "image noise"].set_index("dof")["std"]
    crb = res.tables["cramer_rao"].set_index("dof")["cramer_rao_std"]
    assert np.all(np.abs(img / crb - 1) < 0.2)
    allsrc = src[src["source"] == "all sources"].set_index("dof")["std"]
    assert np.all(allsrc >= img * 0.95)
    assert res.tables["ranking"]["variance_share"].is_monotonic_decreasing


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.update(limts=d.pop("limits")), "limts"),                                 # wrong key
    (lambda d: d["parameters"].update(confidence="high"), "parameters.confidence"),       # wrong type
    (lambda d: d["limits"].pop("rig_std_x_mm"), "limits.rig_std_x_mm"),                   # missing limit
    (lambda d: d["parameters"].update(n_frame=3), "parameters.n_frame"),                  # unknown parameter
    (lambda d: d["limits"].update(rig_std_x_mm="1 mm"), "limits.rig_std_x_mm"),           # not a number
])
def test_bad_protocol_file_is_rejected_naming_the_key(tmp_path, mutate, field):
    data = yaml.safe_load(find_protocol_file("static_repeatability").read_text())
    mutate(data)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError) as e:
        load_spec(str(p))
    assert e.value.field == field and "bad.yaml" in str(e.value)


@pytest.mark.slow
def test_protocols_are_found_by_name_after_a_non_editable_install(tmp_path):
    wheel_dir, target = tmp_path / "wheel", tmp_path / "site"
    whl = build_wheel(wheel_dir)
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(whl)],
                   check=True, capture_output=True)
    code = ("import rigval.protocols as p; print(p.find_protocol_file('distance')); "
            "print(p.load_spec('dynamic').version)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert str(target) in r.stdout and "protocol_files" in r.stdout


def test_dynamic_protocol_without_a_6dof_reference_fits_the_rotary_table():
    from dataclasses import replace
    spec = spec_of("dynamic", parameters={"duration_s": 8.0, "reference": "auto"})
    spec = replace(spec, scenario={**spec.scenario, "motion": {"kind": "rotary_table", "omega_deg_s": 20.0,
                                                               "acceleration_deg_s2": 50.0}},
                   parameters={**spec.parameters, "reference": "rotary_table"})
    res = run_protocol(spec)
    assert res.summary["reference"] == "rotary_table" and res.notes and "flatter" in res.notes[0]
    axis = np.array(res.summary["motion_fit"]["axis"])
    assert abs(abs(axis[2]) - 1.0) < 1e-3                 # the table turns about the vertical
    s = res.tables["dof_errors"].set_index("quantity")["std"]
    # the residuals are the rig's noise: of the order of the probe-referenced dynamic errors; with the
    # table's encoder, the rotation about the axis is checked too
    assert "encoder" in res.notes[0]
    assert 0.2 < s["x_mm"] < 1.5 and 0.002 < s["rz_deg"] < 0.03, s.to_dict()


def test_motion_fits_recover_the_mechanism_and_leave_the_noise():
    from rigval.geometry import perturb_pose, pose_difference
    from rigval.metrology.motion_fit import fit_linear_rail, fit_rotary_table
    from rigval.simulate.motion import LinearRail, RotaryTable
    from rigval.simulate.scene import default_pose
    rng = np.random.default_rng(0)
    T0 = default_pose()
    table = RotaryTable(T0, omega_deg_s=20.0, axis_point_mm=(T0[0, 3] + 300.0, T0[1, 3], 0.0),
                        acceleration_deg_s2=50.0)
    t = np.arange(0.0, 8.0, 0.05)
    noise = np.r_[0.01, 0.01, 0.01, 0.5, 0.5, 0.5]
    noisy = np.stack([perturb_pose(T, np.r_[np.radians(rng.normal(0, noise[:3])), rng.normal(0, noise[3:])])
                      for T in table(t)])
    free, info = fit_rotary_table(noisy)
    enc, _ = fit_rotary_table(noisy, table.angle_deg(t))
    assert np.allclose(np.abs(info["axis"]), [0, 0, 1], atol=1e-3)
    assert np.allclose(info["axis_point_mm"][:2], [T0[0, 3] + 300.0, T0[1, 3]], atol=1.0)
    e_free, e_enc = pose_difference(noisy, free).std(0), pose_difference(noisy, enc).std(0)
    assert e_free[2] < 1e-4 and abs(e_enc[2] / noise[2] - 1) < 0.2          # rz absorbed / checked
    assert np.all(np.abs(e_enc[3:] / noise[3:] - 1) < 0.2)
    rail = LinearRail(T0, speed_mm_s=150.0)
    noisy = np.stack([perturb_pose(T, np.r_[np.radians(rng.normal(0, noise[:3])), rng.normal(0, noise[3:])])
                      for T in rail(t)])
    model, info = fit_linear_rail(noisy)
    e = pose_difference(noisy, model).std(0)
    assert np.allclose(np.abs(info["direction"]), [1, 0, 0], atol=1e-3) and e[3] < 0.01   # travel absorbed
    assert np.all(np.abs(e[4:] / noise[4:] - 1) < 0.2)


def test_no_protocol_is_known_by_name_outside_its_module_and_file():
    """The command line, the report (code and templates) and the history use the Protocol interface only: no
    registered protocol's name appears in them, as a word or a string."""
    import re
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    files = [*sorted((root / "validate" / "cli").glob("*.py")), *sorted((root / "validate" / "report").glob("*.py")),
             *sorted((root / "validate" / "history").glob("*.py")), *sorted((root / "reports").glob("*.*"))]
    names = sorted(registry())
    assert len(names) >= 6 and len(files) >= 8
    found = [f"{f.relative_to(root)}: {name}" for f in files for name in names
             if re.search(rf"\b{name}\b", f.read_text(encoding="utf-8"))]
    assert not found, found
