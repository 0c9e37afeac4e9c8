"""Encoder logs: the names of the gimbal-log format "sgcmg-log/1" and of loading logs of any format.

Kept as the one place the package (and older code) imports these from; the code lives in
``identification._gimballog`` (``GimbalLog``, ``load_log``, ``write_log``), ``._gimbal_rules``
(columns, sidecar schema, checks and limits), ``._logio`` (``LogError``, ``LogWarning``,
``file_sha256``: shared by both formats) and ``._load`` (``load_logs``: either format).  The format
is documented in docs/log_format.md.
"""

from __future__ import annotations

# The plausibility limits stay importable from here too (docs/log_format.md).
from ._gimbal_rules import (  # noqa: F401
    ANGLE_MAX_RAD,
    COLUMNS,
    CONSTANT_INPUTS,
    DRIVE_FREQUENCY_MAX_HZ,
    DRIVE_FREQUENCY_MIN_HZ,
    DRIVE_VOLTAGE_MAX_V,
    FLYWHEEL_MAX_RPM,
    GAP_FACTOR,
    LOG_FORMAT,
    PERIOD_RTOL,
    SHORT_STEP_FACTOR,
    SIDECAR_KEYS,
    WRAP_MAX_TURNS,
)
from ._gimballog import GimbalLog, load_log, write_log
from ._load import load_logs
from ._logio import LogError, LogWarning, file_sha256

__all__ = [
    "LOG_FORMAT",
    "COLUMNS",
    "CONSTANT_INPUTS",
    "SIDECAR_KEYS",
    "LogError",
    "LogWarning",
    "GimbalLog",
    "load_log",
    "load_logs",
    "write_log",
    "file_sha256",
]
