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
    """The lab-editable protocol files and the acceptance plan (``protocols/``).

    Returns
    -------
    Path, a folder.
    """
    return _package_dir("rigval.protocol_files")


def template_dir() -> Path:
    """The report templates and their stylesheet (``reports/``).

    Returns
    -------
    Path, a folder.
    """
    return _package_dir("rigval.report_templates")


def reference_data_dir() -> Path:
    """The paper's result tables and the bundled sample capture (``reference_data/``).

    Returns
    -------
    Path, a folder.
    """
    return _package_dir("rigval.reference_data")


def sample_session_dir() -> Path:
    """The bundled sample session folder (``reference_data/sample_session``).

    Returns
    -------
    Path, a folder.
    """
    return reference_data_dir() / "sample_session"


#: The entry-point group under which plug-ins register their protocols (docs/plugins.md).
PROTOCOL_ENTRY_POINTS = "rigval.protocols"


def shipped_protocol_files() -> list[tuple[str, str, str, Path]] | None:
    """``(name, version, title, path)`` of each protocol file shipped with the package, read without
    importing any protocol (for ``rigval protocols``), sorted by name.

    Returns
    -------
    list of ``(name, version, title, path)``, or None when plug-ins are installed (their files are known only
    once they are loaded: ask the registry) or a shipped file cannot be read (the registry names the problem).
    """
    from importlib.metadata import entry_points
    if entry_points(group=PROTOCOL_ENTRY_POINTS):
        return None
    import yaml
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    out = []
    for path in sorted(protocol_dir().glob("*.yaml")):
        if path.stem.endswith("_plan"):
            continue
        try:
            data = yaml.load(path.read_text(encoding="utf-8"), Loader=loader)
        except (yaml.YAMLError, UnicodeDecodeError):
            return None                     # a file that is not right: the registry names the problem
        if not isinstance(data, dict):
            return None
        out.append((path.stem, str(data.get("version", "")), str(data.get("title") or data.get("protocol")), path))
    return out
