"""Load logs of any registered format: ``load_logs`` picks each file's loader by its sidecar's "format".

A log is ``NAME.csv`` plus its JSON sidecar ``NAME.json``.  The loaders are a registry,
:data:`LOG_LOADERS` (format name -> loader): "axis-log/1" is loaded with ``load_axis_log`` (an
``AxisLog``), and a sidecar of no registered format with ``load_log`` (a ``GimbalLog``, whose checks
then report a wrong or missing format).  A new format plugs in with :func:`register_log_format`.  A
folder stands for every ``*.csv`` in it.  The formats are documented in docs/log_format.md.  This
module sits above the format modules (they import only the I/O core, ``_logio`` and ``_sidecar``), so there is no
import circle.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ._axislog import AXIS_LOG_FORMAT, load_axis_log
from ._gimbal_rules import LOG_FORMAT
from ._gimballog import load_log
from ._logio import LogError
from ._sidecar import sidecar_format

__all__ = ["load_logs", "register_log_format", "LOG_LOADERS"]

LOG_LOADERS: dict[str, Callable] = {LOG_FORMAT: load_log, AXIS_LOG_FORMAT: load_axis_log}
"""Format name (a sidecar's "format") -> its loader ``loader(path, **kwargs) -> log``.  The
gimbal's loader also takes the files of no registered format (its checks name the problem)."""


def register_log_format(name: str, loader: Callable, *, replace: bool = False) -> None:
    """Make ``load_logs`` (and so ``sgcmg fit``) read logs whose sidecar declares ``format: name``.

    Args:
        name: the format's name, as its sidecars write it (e.g. "mybench-log/1").
        loader: ``loader(path, **kwargs)`` returning a log object a fit model's ``prepare``
            accepts; it should raise ``LogError`` naming the file, the problem and the fix.
        replace: allow replacing a registered loader (default: refused, so that two plug-ins
            cannot silently fight over one name).

    Raises:
        ValueError: ``name`` is registered already and ``replace`` is False.
    """
    if name in LOG_LOADERS and not replace:
        raise ValueError(f"log format {name!r} is registered already; pass replace=True to replace its loader")
    LOG_LOADERS[name] = loader


_LOG_PATTERN = "*.csv"


def _folder_logs(folder: Path) -> list[Path]:
    """The logs of a folder (its ``*.csv`` files, sorted); none is an error naming the folder."""
    found = sorted(folder.glob(_LOG_PATTERN))
    if found:
        return found
    try:
        others = sorted(p.name for p in folder.iterdir())
    except OSError:  # an unreadable folder: glob found nothing either
        others = []
    held = (
        "it is empty"
        if not others
        else (
            f"it holds {len(others)} other entr{'y' if len(others) == 1 else 'ies'}: {', '.join(others[:5])}"
            + (", ..." if len(others) > 5 else "")
        )
    )
    misspelt = [n for n in others if n.lower().endswith(".csv")]
    fix = (
        f"file names are case-sensitive: rename {misspelt[0]} to end in .csv"
        if misspelt
        else "pass the folder that holds the logs, or the logs' .csv files themselves"
    )
    raise LogError(
        folder,
        f"the folder holds no logs: looked for {_LOG_PATTERN} files (each log is NAME.csv "
        f"with its sidecar NAME.json) and found none; {held}",
        fix,
    )


def _expand(paths) -> list[Path]:
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for p in paths:
        p = Path(os.fspath(p))
        out.extend(_folder_logs(p) if p.is_dir() else [p])
    return out


def load_logs(paths, **kwargs) -> list:
    """Load several logs, each with the loader its sidecar's format names (``LOG_LOADERS``).

    A log whose sidecar declares "axis-log/1" is loaded with ``load_axis_log`` (an ``AxisLog``), one
    of no registered format with ``load_log`` (a ``GimbalLog``).

    Args:
        paths: a path or an iterable of paths; each a log (its .csv, its .json or its stem) or a
            folder, which stands for every ``*.csv`` in it, sorted.
        **kwargs: keyword arguments as for ``load_log`` (``min_samples``, ``max_rate_rad_s``), for the
            gimbal logs only (the loaders of other formats get none).

    Returns:
        One loaded log per file, in the order given (a folder's logs sorted by name).

    Raises:
        LogError: a malformed log, or a folder without a ``*.csv`` (the error names it).
    """
    out = []
    for p in _expand(paths):
        loader = LOG_LOADERS.get(sidecar_format(p) or "", load_log)
        out.append(loader(p, **kwargs) if loader is load_log else loader(p))
    return out
