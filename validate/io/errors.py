"""The one error type users see for bad input files, and safe writing."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class InputError(Exception):
    """A user's input file is wrong.

    The message names the file, the line or field, what was expected and, where
    possible, what to do. The command line prints it without a traceback and exits 2.
    """

    def __init__(self, path, problem: str, *, line: int | None = None, field: str | None = None,
                 expected: str | None = None, hint: str | None = None):
        self.path = str(path)
        self.line = line
        self.field = None if field is None else _short(str(field))
        self.problem = _short(problem)
        self.expected = None if expected is None else _short(expected)
        self.hint = None if hint is None else _short(hint)
        where = self.path
        if line is not None:
            where += f", line {line}"
        if self.field is not None:
            where += f", field '{self.field}'"
        msg = f"{where}: {self.problem}"
        if self.expected:
            msg += f"; expected {self.expected}"
        if self.hint:
            msg += f". {self.hint}"
        super().__init__(msg)

    def __reduce__(self):
        # raised in a worker process (spot extraction of an image session), it must cross back whole
        return _input_error, (self.path, self.problem, self.line, self.field, self.expected, self.hint)


LONG_TOKEN = 120        # characters without a space: a value echoed from a file (a name of 1 MB) is cut


def _short(text: str) -> str:
    """``text`` with every run of more than :data:`LONG_TOKEN` characters without a space cut to its first 60
    and its length: a message names what it found, never echoes a file's megabytes."""
    import re
    return re.sub(r"\S{%d,}" % (LONG_TOKEN + 1), lambda m: f"{m.group(0)[:60]}... ({len(m.group(0))} characters)",
                  str(text))


def _input_error(path, problem, line, field, expected, hint) -> InputError:
    return InputError(path, problem, line=line, field=field, expected=expected, hint=hint)


def check_keys(path, mapping: dict, allowed, where: str = "") -> None:
    """Refuse a key of ``mapping`` that is not in ``allowed``, naming it and the closest known key.

    ``where`` prefixes the field name (``cameras[0].``); a misspelt key never passes silently
    (``distorsion`` for ``distortion`` would otherwise zero the distortion).

    Parameters
    ----------
    path : the file, for the error.
    mapping : dict, the entries read.
    allowed : iterable of str, the keys the format knows.
    where : str, the mapping's place in the file.

    Raises
    ------
    InputError
        Naming the first unknown key and the closest known one.
    """
    import difflib
    allowed = sorted(allowed)
    for key in mapping:
        if key not in allowed:
            close = difflib.get_close_matches(str(key)[:200], allowed, n=1, cutoff=0.6)
            shown = str(key) if len(str(key)) <= 80 else f"{str(key)[:60]}... ({len(str(key))} characters)"
            raise InputError(path, f"unknown key '{shown}'", field=f"{where}{shown}",
                             expected=f"one of {allowed}",
                             hint=f"Did you mean '{close[0]}'?" if close else None)


def _stem(path: Path) -> str:
    """The start of ``path``'s name for a temporary name beside it: short enough that the temporary
    name (with its random part and suffix) fits where the final name fits."""
    return path.name[:180]


@contextmanager
def atomic_write(path, mode: str = "w", *, overwrite: bool = False, **kwargs):
    """Write ``path`` through a temporary file renamed into place only on success.

    An existing file is kept (``FileExistsError``) unless ``overwrite``; an
    exception inside the block leaves nothing under the final name.

    Parameters
    ----------
    path : the file's final name.
    mode : str, ``open``'s mode (``"w"``, ``"wb"``).
    overwrite : bool, replace an existing file.
    **kwargs : ``open``'s other arguments (``encoding``).

    Yields
    ------
    the open temporary file.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{_stem(path)}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())          # mkstemp makes 0600; a result is as readable as any file
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc    # a full disk: name the file it was for
        raise


@contextmanager
def atomic_folder(path, *, overwrite: bool = False):
    """Build a folder under a temporary name, renamed to ``path`` only when the block succeeds.

    An existing folder is kept (``FileExistsError``) unless ``overwrite``; after a failure
    nothing is left under either name.

    Parameters
    ----------
    path : the folder's final name.
    overwrite : bool, replace an existing folder (swapped in one step; the old one removed after).

    Yields
    ------
    pathlib.Path, the temporary folder to fill.
    """
    import shutil
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{_stem(path)}.", suffix=".partial", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())          # mkdtemp makes 0700
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        # swap in one step, so the final name always holds one whole result; the old one is then
        # removed from under the temporary name (a kill during that leaves only a stale .partial)
        _exchange(tmp, path)
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        tmp.rename(path)


def _exchange(a: Path, b: Path) -> None:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); elsewhere move the old one aside
    first, which leaves the final name empty for the moment between two renames."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        renameat2 = None
    if renameat2 is not None:
        AT_FDCWD, RENAME_EXCHANGE = -100, 2
        if renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
            return
    aside = Path(tempfile.mkdtemp(prefix=f".{b.name}.", suffix=".old", dir=b.parent))
    aside.rmdir()
    b.rename(aside)
    a.rename(b)
    aside.rename(a)


def read_json_document(path, fmt: str, versions=(1,)) -> dict:
    """A JSON file written by the suite, checked for its ``format`` and ``format_version``.

    Parameters
    ----------
    path : the file.
    fmt : str, the ``format`` it must state.
    versions : iterable of int, the ``format_version`` values read.

    Returns
    -------
    dict, the document.

    Raises
    ------
    InputError
        For a missing file, invalid JSON, or another format or version.
    """
    import json
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "not found", expected=f"a '{fmt}' file written by rigval") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg})", line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("format") != fmt or doc.get("format_version") not in versions:
        raise InputError(path, f"not a {fmt} file of a known version", field="format",
                         expected=f"format '{fmt}', format_version in {list(versions)}")
    return doc
