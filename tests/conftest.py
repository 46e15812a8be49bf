import io
import os
import shutil
import time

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


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def open_in_browser(html_path, tmp_path):
    """Open a file in real headless Chromium: images, broken images, console errors, scripts, screenshot spread."""
    if _chromium() is None or shutil.which("chromedriver") is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install chromium and chromium-driver (see .ci/run)")
        pytest.skip("no Chromium on this machine")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = _chromium()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,900"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    try:
        driver.get(html_path.resolve().as_uri())
        time.sleep(0.5)
        out = {"images": driver.execute_script("return document.images.length"),
               "broken": driver.execute_script(
                   "return Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0).length"),
               "errors": [e for e in driver.get_log("browser") if e["level"] == "SEVERE"],
               "scripts": driver.execute_script("return document.scripts.length")}
        png = driver.get_screenshot_as_png()
    finally:
        driver.quit()
    import matplotlib.image as mpimg
    out["screen_std"] = float(mpimg.imread(io.BytesIO(png), format="png").std())
    return out
