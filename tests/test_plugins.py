"""A lab's own protocol as its own distribution: the example in docs/examples, installed into a fresh venv."""

import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "rigval-reprojection-check"


@pytest.fixture(scope="module")
def plugin_python(tmp_path_factory):
    """A fresh venv that sees this environment's packages (rigval and its dependencies: a .pth file adds
    this environment's site directory) and has the example plug-in installed into it by pip (its build
    backend from the package index, as a lab would install theirs)."""
    env_dir = tmp_path_factory.mktemp("plugin-venv")
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    site = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "parent-env.pth").write_text(f"import site; site.addsitedir({sysconfig.get_paths()['purelib']!r})\n")
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", str(EXAMPLE)],
                   check=True, capture_output=True, text=True)
    return python


def rigval(python, *args, cwd):
    env = {**os.environ, "PYTHONWARNINGS": "error::UserWarning:rigval.protocols"}
    return subprocess.run([python, "-m", "rigval", *args], capture_output=True, text=True, cwd=cwd, env=env)


@pytest.mark.slow
def test_example_plugin_is_listed_run_reported_and_trended(plugin_python, tmp_path):
    listed = rigval(plugin_python, "protocols", cwd=tmp_path)
    assert listed.returncode == 0, listed.stderr
    assert "reprojection_check" in listed.stdout and "Reprojection residual per camera" in listed.stdout
    # the suite's own environment does not have it: the venv's installed distribution brings it
    assert "reprojection_check" not in rigval(sys.executable, "protocols", cwd=tmp_path).stdout

    run = rigval(plugin_python, "run", "reprojection_check", "--out", "result", cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr            # the nominal synthetic rig conforms
    assert "CONFORMS" in run.stdout and (tmp_path / "result" / "result.json").is_file()

    (tmp_path / "plan.yaml").write_text("plan: acceptance\nformat_version: 1\nversion: '1.0'\n"
                                        "title: Acceptance with a lab's own protocol\n"
                                        "protocols: [reprojection_check]\n")
    for out, date, extra in (("acc", "2026-10-10T09:00:00+00:00", []),
                             ("acc2", "2026-11-10T09:00:00+00:00", ["--not-baseline"])):
        acc = rigval(plugin_python, "acceptance", "--plan", str(tmp_path / "plan.yaml"), "--out", out,
                     "--history", "h.sqlite", "--date", date, *extra, cwd=tmp_path)
        assert acc.returncode == 0, acc.stdout + acc.stderr
    html = (tmp_path / "acc" / "report.html").read_text(encoding="utf-8")
    assert "Reprojection residual per camera" in html and "Mean RMS reprojection residual per camera" in html
    assert (tmp_path / "acc" / "report.pdf").read_bytes().startswith(b"%PDF")

    trend = rigval(plugin_python, "trend", "--rig", "SIM-RIG-0001", "--history", "h.sqlite", "--out", "trend",
                   cwd=tmp_path)
    assert trend.returncode == 0, trend.stdout + trend.stderr
    trend_html = (tmp_path / "trend.html").read_text(encoding="utf-8")
    assert "mean RMS reprojection residual, cam0: runs with 2 u bars" in trend_html      # its control chart
