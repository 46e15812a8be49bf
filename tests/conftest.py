import numpy as np
import pytest

from validate.simulate.scene import default_pose, make_scene, visible_leds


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
