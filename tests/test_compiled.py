"""The compiled kernels' disk cache: a change to a kernel's callee in another file compiles the caller again."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import rigval

PREDICT = """
import json, sys
import numpy as np
import rigval
from rigval.geometry.camera import Camera
from rigval.geometry.rig import Rig
from rigval.estimator.tracking.correspondence import predicted_image
assert rigval.__file__.startswith(sys.argv[1]), rigval.__file__
rig = Rig([Camera("c", 1000, 800, 900.0, 900.0, 500.0, 400.0, np.array([-0.2, 0.1, 0.0, 0.0, 0.0]))],
          np.eye(4)[None])
X = np.array([[100.0, 50.0, 1000.0], [-300.0, 200.0, 1500.0]])
print(json.dumps(predicted_image(rig, X, np.eye(4))[2].tolist()))
"""


def _predicted(copy: Path, cache: Path) -> np.ndarray:
    env = dict(os.environ, PYTHONPATH=str(copy.parent), NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", PREDICT, str(copy)], capture_output=True, text=True, env=env,
                         cwd=copy.parent, check=True)
    return np.array(json.loads(out.stdout))


def test_a_changed_projection_in_its_own_file_reaches_the_cached_kernel_of_another_file_that_calls_it(tmp_path):
    """The tracker's predicted image (``correspondence.py``) calls the lens model (``geometry/camera.py``).
    In a copy of the package, with one compile cache: first the predicted pixels as shipped, against OpenCV's
    ``projectPoints``; then, after the copy's radial-tangential model is changed (k1 read as twice itself),
    the pixels of the changed model (OpenCV with k1 doubled). Without the suite's stamp on the cache, the
    second run loads the first run's machine code of the predicted image and gives the old pixels."""
    import cv2
    copy = tmp_path / "rigval"
    shutil.copytree(Path(rigval.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    X = np.array([[100.0, 50.0, 1000.0], [-300.0, 200.0, 1500.0]])
    K = np.array([[900.0, 0.0, 500.0], [0.0, 900.0, 400.0], [0.0, 0.0, 1.0]])

    def opencv(k1):
        return cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array([k1, 0.1, 0.0, 0.0, 0.0]))[0].reshape(-1, 2)

    assert np.abs(_predicted(copy, cache) - opencv(-0.2)).max() < 1e-9
    camera = copy / "geometry" / "camera.py"
    text = camera.read_text(encoding="utf-8")
    old = "k1, k2, p1, p2, k3, k4, k5, k6 = d[0], d[1],"
    assert text.count(old) == 1
    camera.write_text(text.replace(old, "k1, k2, p1, p2, k3, k4, k5, k6 = 2.0 * d[0], d[1],"), encoding="utf-8")
    assert np.abs(_predicted(copy, cache) - opencv(-0.4)).max() < 1e-9


def test_a_resection_from_read_only_or_strided_arrays_compiles_no_kernel_again():
    """A resection's inputs as a pandas table gives them (Fortran-ordered, read-only views) reach its kernels
    with the types of C-ordered writable arrays: numba compiles a kernel once per array type, and the main
    job's first run had compiled the usable-observations kernel a second time in a protocol (0.4 s)."""
    import pandas as pd
    from rigval.estimator.pose import collinearity, robust_fit
    from rigval.estimator.pose.resection import resect
    from rigval.geometry import perturb_pose
    from rigval.simulate.scene import SceneConfig, default_pose, make_scene, visible_leds
    scene = make_scene(SceneConfig())
    T = default_pose()
    cam, led, uv = visible_leds(scene, T)
    X = scene.control_field.xyz[led]
    prior = perturb_pose(T, np.r_[np.radians([0.5, -0.5, 0.2]), [5.0, -3.0, 2.0]])
    first = resect(scene.rig, cam, uv, X, prior, sigma_px=0.1)
    kernels = (collinearity.usable_observations, robust_fit.attempt_kernel)
    before = [len(k.signatures) for k in kernels]
    table = pd.DataFrame({"u": uv[:, 0], "v": uv[:, 1], "x": X[:, 0], "y": X[:, 1], "z": X[:, 2]})
    uv_f, X_f = table[["u", "v"]].to_numpy(), table[["x", "y", "z"]].to_numpy()
    X_ro = np.asfortranarray(X_f)
    X_ro.flags.writeable = False
    again = resect(scene.rig, cam, uv_f, X_ro, prior, sigma_px=np.full(len(cam), 0.1)[::-1])
    assert [len(k.signatures) for k in kernels] == before
    assert np.array_equal(again.T_world_rig, first.T_world_rig)


def test_a_rig_of_radial_tangential_lenses_compiles_no_fisheye_code():
    """The loops over points take ``any_equidistant`` (None or True): with None, numba prunes the equidistant
    pass, so the fresh installation of a rig without a fisheye lens does not compile it. Each loop is compiled
    here afresh (no cache) for both, and its machine code is searched for the arctangent only that model calls.
    The mixed rig of ``test_fisheye`` checks that the pass runs when the argument is True."""
    import re

    import numba

    from rigval.estimator.pose import collinearity
    from rigval.estimator.tracking import correspondence
    from rigval.geometry import camera
    from rigval.geometry.camera import Camera, any_equidistant
    from rigval.geometry.rig import Rig

    pinhole = Camera("p", 640, 480, 500.0, 500.0, 320.0, 240.0, np.array([-0.1, 0.01, 0.0, 0.0, 0.0]))
    fisheye = Camera("f", 640, 480, 300.0, 300.0, 320.0, 240.0, np.zeros(4), lens_model="equidistant")
    assert any_equidistant(Rig([pinhole], np.eye(4)[None]).per_camera_arrays()[2]) is None
    assert Rig([pinhole, fisheye], np.tile(np.eye(4), (2, 1, 1))).any_equidistant is True

    m = 4
    X = np.column_stack([np.linspace(-100.0, 100.0, m), np.zeros(m), np.full(m, 1000.0)])
    f, c, d = np.full((m, 2), 500.0), np.full((m, 2), 320.0), np.tile(pinhole.lens, (m, 1))
    R, t = np.eye(3), np.zeros(3)
    calls = {
        camera._project_many: lambda ae: (X, f, c, d, np.empty((m, 2)), np.empty((m, 2, 3)), ae),
        camera._distort_many: lambda ae: (X[:, :2] / 1000.0, d, np.empty((m, 2)), np.empty((m, 2, 2)), ae),
        collinearity.all_rows: lambda ae: (R, t, R[None], t[None], np.zeros(m, np.int64), X, X[:, :2].copy(),
                                           f[:1], c[:1], d[:1], ae, np.empty((m, 2)), np.empty((m, 2, 6)),
                                           np.empty(m, np.bool_)),
        correspondence._project_field: lambda ae: (np.eye(4)[None], np.eye(4), f[:1], c[:1], d[:1], ae,
                                                   np.array([[640.0, 480.0]]), X, 0.0, 1.0),
    }
    for dispatcher, arguments in calls.items():
        fresh = numba.njit(dispatcher.py_func)
        for ae in (None, True):
            fresh(*arguments(ae))
        position = dispatcher.py_func.__code__.co_varnames.index("any_equidistant")
        arctangent = {sig[position]: bool(re.search(r"@atan\b", fresh.inspect_llvm(sig))) for sig in fresh.signatures}
        assert arctangent == {numba.types.none: False, numba.types.boolean: True}, dispatcher.py_func.__name__


def test_a_cache_written_by_the_package_under_another_name_is_compiled_again_not_loaded(tmp_path):
    """The same files imported under two names share their cache files (from the source folder, the package
    is also importable as ``validate``). A cache written under one name holds machine code whose globals
    name that name's modules; loaded under the other, where the first is not importable, numba fails with
    ModuleNotFoundError. The module's name is in the cache's stamp: the second name compiles anew."""
    import cv2
    outer = tmp_path / "outer"
    copy = outer / "rigval"
    shutil.copytree(Path(rigval.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (outer / "__init__.py").write_text("", encoding="utf-8")
    cache = tmp_path / "cache"
    under_other_name = PREDICT.replace("import rigval\n", "import outer.rigval as rigval\n").replace(
        "from rigval.", "from outer.rigval.")
    env = dict(os.environ, PYTHONPATH=str(tmp_path), NUMBA_CACHE_DIR=str(cache))
    subprocess.run([sys.executable, "-c", under_other_name, str(copy)], capture_output=True, text=True, env=env,
                   cwd=tmp_path, check=True)
    X = np.array([[100.0, 50.0, 1000.0], [-300.0, 200.0, 1500.0]])
    K = np.array([[900.0, 0.0, 500.0], [0.0, 900.0, 400.0], [0.0, 0.0, 1.0]])
    expected = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array([-0.2, 0.1, 0.0, 0.0, 0.0]))[0]
    assert np.abs(_predicted(copy, cache) - expected.reshape(-1, 2)).max() < 1e-9
