"""Safe array containers: ``.npz`` files of plain arrays plus one JSON metadata record.

No pickle is written or read (``allow_pickle=False``). Writes go to a temporary file in the
destination folder, are flushed to disk, then renamed over the destination
(``os.replace`` is atomic on POSIX and Windows), so a reader never sees a half-written file.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

_META_KEY = "__meta__"


def write_npz_atomic(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict,
                     *, compress: bool = False) -> Path:
    """Write ``arrays`` and the JSON-serialisable ``meta`` to ``path`` atomically."""
    if _META_KEY in arrays:
        raise ValueError(f"array name {_META_KEY!r} is reserved")
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    for name, arr in payload.items():
        if arr.dtype == object:
            raise TypeError(f"array {name!r} has dtype object, which cannot be saved safely")
    payload[_META_KEY] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    # Callable[..., None]: numpy's stubs type **kwds against the allow_pickle keyword.
    save: Callable[..., None] = np.savez_compressed if compress else np.savez
    return write_atomic(path, lambda fh: save(fh, **payload))


def write_atomic(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Write a file atomically: ``write(fh)`` into a temporary file in the destination
    folder (created if missing), flushed to disk, then renamed over ``path``; nothing is
    left behind when ``write`` fails or is interrupted."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class NotNpzError(ValueError):
    """The file is not an ``.npz`` archive at all (no zip signature), not a damaged one."""


#: The first bytes of a zip archive (a local file header), which every ``.npz`` starts with.
_ZIP_MAGIC = b"PK\x03\x04"


def read_npz(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Read a file written by :func:`write_npz_atomic`.

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    NotNpzError
        When it is not an ``.npz`` (zip) archive at all: another kind of file.
    ValueError
        With the reason, when it is a damaged or foreign archive (truncated, corrupt, no
        metadata, metadata not JSON, an array that would need pickle).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        # np.load would try other formats, and its message for those suggests allow_pickle
        with path.open("rb") as fh:
            head = fh.read(len(_ZIP_MAGIC))
        if head == _ZIP_MAGIC:
            raise ValueError("truncated .npz archive: the file ends before the archive's "
                             "table of contents")
        raise NotNpzError("not an .npz archive")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ValueError(f"corrupt .npz archive: {exc}") from None
    except ValueError as exc:
        if str(exc).startswith("Object arrays cannot be loaded"):  # numpy's words for pickle
            raise ValueError("the archive holds pickled Python objects, which rmvm never "
                             "writes and does not load") from None
        reason = str(exc)
        if "allow_pickle" in reason:  # numpy's advice to trust the file: never passed on
            reason = "an array header that cannot be read safely"
        raise ValueError(f"corrupt array in the .npz archive: {reason}") from None
    if _META_KEY not in arrays:
        raise ValueError("no metadata record")
    try:
        meta = json.loads(arrays.pop(_META_KEY).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"metadata is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError("metadata is not a JSON object")
    return arrays, meta
