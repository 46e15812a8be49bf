"""Where the files shipped with the package are: protocol files, report templates, reference data.

They are found through the import system (``importlib.resources``), so the same code serves an
editable install (the working copy's ``protocols/``, ``reports/`` and ``reference_data/``) and a
wheel (the copies installed as ``rigval.protocol_files``, ``rigval.report_templates`` and
``rigval.reference_data``); nothing depends on the current directory.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def _package_dir(package: str) -> Path:
    return Path(str(resources.files(package)))


def protocol_dir() -> Path:
    """The lab-editable protocol files and the acceptance plan (``protocols/``)."""
    return _package_dir("rigval.protocol_files")


def template_dir() -> Path:
    """The report templates and their stylesheet (``reports/``)."""
    return _package_dir("rigval.report_templates")


def reference_data_dir() -> Path:
    """The paper's result tables and the bundled sample capture (``reference_data/``)."""
    return _package_dir("rigval.reference_data")


def sample_session_dir() -> Path:
    """The bundled sample session folder (``reference_data/sample_session``)."""
    return reference_data_dir() / "sample_session"
