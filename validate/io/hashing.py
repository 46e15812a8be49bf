"""The SHA-256 of a file, read in chunks: a bag or a TIFF stack of gigabytes is hashed in bounded memory."""

from __future__ import annotations

import hashlib
from pathlib import Path

CHUNK_BYTES = 1 << 20


def file_sha256(path) -> str:
    """Hex SHA-256 of the file ``path``, read :data:`CHUNK_BYTES` at a time.

    Parameters
    ----------
    path : the file.

    Returns
    -------
    str, 64 hex digits.
    """
    h = hashlib.sha256()
    with open(Path(path), "rb") as fh:
        for block in iter(lambda: fh.read(CHUNK_BYTES), b""):
            h.update(block)
    return h.hexdigest()
