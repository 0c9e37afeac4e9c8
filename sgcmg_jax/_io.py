"""Atomic file writes: a result is either the old file or the whole new one, never half of it."""

from __future__ import annotations

import json
import os
import secrets
import stat
from typing import Any

import numpy as np


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``.

    The new file gets the mode a plain ``open()`` would give it (the umask's), or keeps the mode of
    the file it replaces.

    Args:
        path: the file to write; its folder is made if missing.
        data: the content.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    # created as open() would (0666 less the umask), not as mkstemp's private 0600; the name is
    # unique to this write, O_EXCL refuses any clash
    tmp = os.path.join(folder, f".tmp-{secrets.token_hex(8)}-{os.path.basename(path)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if os.path.exists(path):
            os.chmod(tmp, stat.S_IMODE(os.stat(path).st_mode))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, as ``atomic_write_bytes`` does.

    Args:
        path: the file to write; its folder is made if missing.
        text: the content.
    """
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as 2-space indented JSON with a final newline to ``path`` atomically.

    NumPy scalars become numbers and NumPy arrays lists, so results can be written as computed.

    Args:
        path: the file to write; its folder is made if missing.
        obj: the document: JSON types, NumPy scalars and arrays.

    Raises:
        TypeError: ``obj`` holds a value JSON cannot represent.
    """
    atomic_write_text(path, json.dumps(obj, indent=2, default=_numpy_to_json) + "\n")


def _numpy_to_json(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))
