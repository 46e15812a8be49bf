"""rigval: accuracy validation and metrology reports for multi-camera 6-DOF rigs.

The import name is ``rigval``, the distribution's (before 0.2.0 it was ``validate``; see the README).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rigval")        # one place: the package metadata (pyproject.toml)
except PackageNotFoundError:               # run from a source tree that was never installed
    __version__ = "0+unknown"
