"""Identification of SGCMG friction and stiffness parameters from encoder logs.

Builds on ``sgcmg_jax``'s public API only.  Logs use the "sgcmg-log/1" format (docs/log_format.md):
``load_log`` validates one and returns a ``GimbalLog``; ``write_log`` writes one exactly.
``synthesize`` makes realistic synthetic logs from an experiment description; ``fit`` fits free
parameters with Levenberg-Marquardt (optimistix) or optax, with Gauss-Newton error bars.
"""

from ._experiment import ExperimentError, experiment_from_log, experiment_inputs, load_experiment
from ._fit import DEFAULT_FREE, FitOptions, FitResult, Problem, fit, multistart, result_document, write_result
from ._logs import GimbalLog, LogError, LogWarning, file_sha256, load_log, load_logs, write_log
from ._synthesize import synthesize
from ._transform import FitSpecError, ParameterTransform

__all__ = [
    "DEFAULT_FREE", "ExperimentError", "FitOptions", "FitResult", "FitSpecError", "GimbalLog", "LogError",
    "LogWarning", "ParameterTransform", "Problem", "experiment_from_log", "experiment_inputs", "file_sha256",
    "fit", "load_experiment", "multistart", "load_log", "load_logs", "result_document", "synthesize", "write_log", "write_result",
]
