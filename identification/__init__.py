"""Identification of SGCMG friction and stiffness parameters from encoder logs.

Builds on ``sgcmg_jax``'s public API only.  Logs use the "sgcmg-log/1" format (docs/log_format.md):
``load_log`` validates one and returns a ``GimbalLog``; ``write_log`` writes one exactly.
"""

from ._logs import GimbalLog, LogError, LogWarning, file_sha256, load_log, load_logs, write_log

__all__ = ["GimbalLog", "LogError", "LogWarning", "file_sha256", "load_log", "load_logs", "write_log"]
