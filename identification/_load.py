"""Load logs of either format: ``load_logs`` picks the loader of each file by its sidecar's "format".

A log is ``NAME.csv`` plus its JSON sidecar ``NAME.json``; a sidecar declaring "axis-log/1" is
loaded with ``load_axis_log`` (an ``AxisLog``), any other with ``load_log`` (a ``GimbalLog``, whose
checks then report a wrong or missing format).  A folder stands for every ``*.csv`` in it.  The
formats are documented in docs/log_format.md.  This module sits above both format modules (they
import only ``identification._logio``), so there is no import circle.
"""

from __future__ import annotations

import os
from pathlib import Path

from ._axislog import AXIS_LOG_FORMAT, load_axis_log
from ._gimballog import load_log
from ._logio import LogError
from ._sidecar import sidecar_format

__all__ = ["load_logs"]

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
    """Load several logs of either format.

    A log whose sidecar declares "axis-log/1" is loaded with ``load_axis_log`` (an ``AxisLog``), any
    other with ``load_log`` (a ``GimbalLog``).

    Args:
        paths: a path or an iterable of paths; each a log (its .csv, its .json or its stem) or a
            folder, which stands for every ``*.csv`` in it, sorted.
        **kwargs: keyword arguments as for ``load_log`` (``min_samples``, ``max_rate_rad_s``), for the
            gimbal logs only.

    Returns:
        One loaded log per file, in the order given (a folder's logs sorted by name).

    Raises:
        LogError: a malformed log, or a folder without a ``*.csv`` (the error names it).
    """
    return [load_axis_log(p) if sidecar_format(p) == AXIS_LOG_FORMAT else load_log(p, **kwargs) for p in _expand(paths)]
