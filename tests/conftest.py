"""Fixtures the tests share (their helpers are in helpers.py).

The tests run linear algebra single-threaded: the suite's processes (two pytest-xdist workers, the
acceptance's pool workers) already fill the cores, and OpenBLAS's threads, which spin while they wait
for work, took the other worker's core: on 2 cores the suite took twice as long. This must be set
before NumPy is first imported, so it stands before every import here; a value already set wins.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from rigval.simulate.scene import default_pose, make_scene, visible_leds


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true",
                     help="also run the tests marked slow (the README's test command and CI do)")


def pytest_collection_modifyitems(config, items):
    """The default run leaves out the tests marked slow (a quick loop while developing); ``--slow`` runs
    everything, as the README's test command and CI do, so no check is dropped from CI."""
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --slow (the README's test command does)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def scene():
    return make_scene()


@pytest.fixture(scope="session")
def frame(scene):
    """The default scenario at its default pose: (camera_index, points_world, uv, T_world_rig)."""
    T = default_pose()
    cam, led, uv = visible_leds(scene, T)
    return cam, scene.control_field.xyz[led], uv, T


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _private_history(tmp_path, monkeypatch):
    """Every test writes its runs to its own history database, never the working folder's."""
    monkeypatch.setenv("RIGVAL_HISTORY", str(tmp_path / "history.sqlite"))
