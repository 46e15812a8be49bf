"""Static relative pose against a 6-DOF reference: the error of a station pair, and the verdicts it gives."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM
from rigval.protocols import load_spec, run_protocol
from rigval.protocols.base import derive_spec
from rigval.protocols.builtin.static_relative_pose import pair_error


def _T(rotvec_deg, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec_deg, degrees=True).as_matrix()
    T[:3, 3] = t
    return T


def test_pair_error_is_the_reference_relative_pose_against_the_rigs():
    """Built with SciPy's rotations: a rig relative pose off the reference's by a known rotation and translation
    (in the rig's axes at the first station) gives exactly that error, whatever the tracker placement and the
    probe's mounting; the same poses give zero."""
    rng = np.random.default_rng(3)
    Ti, Tj = _T(rng.normal(0, 20, 3), rng.normal(0, 800, 3)), _T(rng.normal(0, 20, 3), rng.normal(0, 800, 3))
    mount, tracker = _T([3.0, -5.0, 30.0], [10.0, -20.0, 180.0]), _T([0.0, 0.0, -40.0], [3000.0, -2000.0, -900.0])
    probe = lambda T: tracker @ T @ mount                                        # noqa: E731
    assert np.allclose(pair_error(Ti, Tj, probe(Ti), probe(Tj), mount), 0.0, atol=1e-9)
    err = _T([0.004, -0.007, 0.002], [0.05, -0.12, 0.03])
    Tj_rig = Ti @ (np.linalg.inv(Ti) @ Tj) @ err                                 # rig relative pose = ref @ err
    e = pair_error(Ti, Tj_rig, probe(Ti), probe(Tj), mount)
    assert np.allclose(e[:3], [0.004, -0.007, 0.002], atol=1e-9) and np.allclose(e[3:], [0.05, -0.12, 0.03], atol=1e-9)


@pytest.mark.parametrize("capture, outcome", [
    ({}, CONFORMS),                                                              # the nominal rig and field
    ({"extrinsic_error": {"cam0": [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]}}, DOES_NOT_CONFORM),   # a 0.02 deg rig calibration error
    ({"control_field_scale_ppm": 500.0}, DOES_NOT_CONFORM),                       # a 0.05 % field scale error
])
@pytest.mark.slow
def test_verdicts_find_a_rig_calibration_rotation_and_a_field_scale_error(capture, outcome):
    spec = load_spec("static_relative_pose")
    spec = derive_spec(spec, scenario={**spec.scenario, "capture": {**spec.scenario["capture"], **capture}})
    result = run_protocol(spec)
    assert result.outcome == outcome, [(v.criterion, v.outcome, v.value, v.U) for v in result.verdicts]
    t = result.tables["pair_errors"]
    assert len(t) == 15 and len(result.verdicts) == 6
    if outcome == CONFORMS:      # the errors are consistent with their stated uncertainty (90 correlated values)
        z = np.concatenate([t[f"e_{d}"] / t[f"u_{d}"] for d in ("x_mm", "y_mm", "z_mm")])
        assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.6, np.sqrt(np.mean(z ** 2))


def test_the_mountings_stated_u_enters_each_pair_as_a_monte_carlo_of_the_mounting_shows():
    """The budget's mounting term against an independent Monte Carlo (SciPy rotations): the true mounting is
    the stated one turned by N(0, u_rot) about each rig axis and shifted by N(0, u_pos); rig and probe poses
    are exact. The std of 4000 pair errors agrees with the first-order u per DOF within 6 %; one error common
    to both stations is not averaged away, and without the stated u the budget has no such term."""
    from rigval.protocols.builtin.static_relative_pose import _pair_covariance
    rng = np.random.default_rng(17)
    Ti, Tj = _T([2.0, -1.0, 5.0], [100.0, 200.0, 0.0]), _T([-3.0, 4.0, 40.0], [1600.0, -700.0, 300.0])
    mount, tracker = _T([0.0, 0.0, 30.0], [0.0, 0.0, 180.0]), _T([0.0, 0.0, -40.0], [3000.0, -2000.0, -900.0])
    u_rot, u_pos = 0.01, 0.05
    errors = []
    for _ in range(4000):
        true_mount = np.eye(4)
        true_mount[:3, :3] = Rotation.from_rotvec(rng.normal(0, u_rot, 3), degrees=True).as_matrix() @ mount[:3, :3]
        true_mount[:3, 3] = mount[:3, 3] + rng.normal(0, u_pos, 3)
        errors.append(pair_error(Ti, Tj, tracker @ Ti @ true_mount, tracker @ Tj @ true_mount, mount))
    mc = np.std(errors, axis=0, ddof=1)
    zero = np.zeros((6, 6))
    u_mount = np.array([u_rot] * 3 + [u_pos] * 3)
    budget = np.sqrt(np.diag(_pair_covariance(Ti, Tj, tracker @ Ti @ mount, tracker @ Tj @ mount, mount, zero, zero,
                                              np.zeros(6), u_mount)))
    assert np.allclose(budget, mc, rtol=0.06), (budget, mc)
    assert mc[3:].max() > 0.1 * u_pos
    assert np.allclose(_pair_covariance(Ti, Tj, tracker @ Ti @ mount, tracker @ Tj @ mount, mount, zero, zero,
                                        np.zeros(6)), 0.0)
