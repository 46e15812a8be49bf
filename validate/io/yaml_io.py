"""YAML input files: the safe loader every reader uses, and numeric matrices and rigid transforms checked.

:func:`load_yaml` reads YAML as a lab and other tools write it (OpenCV's ``%YAML:1.0`` header and
``!!opencv-matrix`` tags included), refusing a key given twice and alias bombs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .errors import InputError

# libyaml's safe loader when PyYAML was built with it (about 10 x faster), else the pure-Python one
_BASE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _SAFE_LOADER(_BASE_LOADER):
    """The safe loader, refusing a key given twice in one mapping (YAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                twice = key in seen
            except TypeError:                # an unhashable key: SafeConstructor refuses it
                break
            if twice:
                raise yaml.constructor.ConstructorError(None, None, f"the key {key!r} is given twice",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_yaml(path) -> dict:
    """A YAML file's mapping (OpenCV's FileStorage YAML too), read safely.

    Parameters
    ----------
    path : the file.

    Returns
    -------
    dict

    Raises
    ------
    InputError
        For a missing file, text that is not UTF-8 or not YAML (with its line), a file that holds no
        mapping, or aliases that expand beyond :data:`MAX_YAML_VALUES` values.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise InputError(path, f"is not UTF-8 text (byte {exc.start})", expected="a YAML text file") from None
    try:
        if text.startswith("%YAML:1.0"):          # OpenCV FileStorage header PyYAML rejects
            text = text.split("\n", 1)[1]
        data = yaml.load(text.replace("!!opencv-matrix", ""), Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise InputError(path, f"not valid YAML ({getattr(exc, 'problem', exc)})",
                         line=None if line is None else line + 1) from None
    if not isinstance(data, dict):
        raise InputError(path, "the file holds no mapping", expected="'key: value' entries")
    if _expanded_size(data, {}) > MAX_YAML_VALUES:
        raise InputError(path, f"its aliases expand to more than {MAX_YAML_VALUES} values",
                         expected="a file whose anchors and aliases (&a, *a) are not nested into an alias bomb")
    return data


MAX_YAML_VALUES = 1_000_000    # values a YAML file may hold once its aliases are expanded


def _expanded_size(value, seen: dict) -> int:
    """How many values ``value`` holds with every alias expanded (a shared list counts each time it
    appears), computed once per distinct object, so an alias bomb is measured without expanding it."""
    if not isinstance(value, (dict, list)):
        return 1
    key = id(value)
    if key not in seen:
        seen[key] = 0                                  # a recursive alias counts as nothing more
        items = value.values() if isinstance(value, dict) else value
        seen[key] = 1 + sum(_expanded_size(v, seen) for v in items)
    return seen[key]


def numeric_matrix(path, value, shape, field):
    """``value`` as a float array of ``shape``, finite; refused naming ``field`` otherwise.

    Parameters
    ----------
    path : the file, for the error.
    value : the entry read (nested lists, or a flat list of as many numbers).
    shape : tuple of int.
    field : str, the entry's name.

    Returns
    -------
    numpy.ndarray of ``shape``, float.
    """
    try:
        a = np.asarray(value, dtype=float)
        if a.size == int(np.prod(shape)):
            a = a.reshape(shape)
    except (TypeError, ValueError):
        raise InputError(path, "not a numeric matrix", field=field,
                         expected=f"a {shape[0]}x{shape[1] if len(shape) > 1 else ''} list of numbers") from None
    if a.shape != tuple(shape) or not np.all(np.isfinite(a)):
        raise InputError(path, f"has shape {a.shape} or non-finite values", field=field,
                         expected=f"{'x'.join(map(str, shape))} finite numbers")
    return a


ORTHONORMAL_TOLERANCE = 1e-4   # |R'R - I| that written decimals leave (4 decimals: about 5e-5)


def rigid_transform(path, value, field, record: dict | None = None):
    """A rigid transform: its rotation re-orthonormalised (the nearest rotation, by SVD) when it is within
    :data:`ORTHONORMAL_TOLERANCE` of one, refused beyond; ``record[field]`` = how far it was.

    Parameters
    ----------
    path : the file, for the error.
    value : the entry read, a 4 x 4 matrix.
    field : str, the entry's name.
    record : dict, optional, where the distance to the nearest rotation is noted.

    Returns
    -------
    (4, 4) array, the rigid transform (translation in the file's unit).
    """
    T = numeric_matrix(path, value, (4, 4), field)
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > ORTHONORMAL_TOLERANCE or np.linalg.det(R) <= 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(path, "is not a rigid transform" + (f" (|R'R - I| = {off:.2g})" if off > 0 else ""),
                         field=field, expected="a 4x4 matrix [[R, t], [0 0 0 1]] with R orthonormal within "
                                               f"{ORTHONORMAL_TOLERANCE:g}, det +1")
    if off > 0:
        if record is not None:
            record[field] = off
        U, _, Vt = np.linalg.svd(R)
        T = T.copy()
        T[:3, :3] = U @ Vt
        T[3] = [0.0, 0.0, 0.0, 1.0]
    return T
