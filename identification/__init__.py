"""Identification of friction and stiffness parameters from encoder logs.

Builds on ``sgcmg_jax``'s public API only.  Gimbal logs use the "sgcmg-log/1" format
(docs/log_format.md): ``load_log`` validates one and returns a ``GimbalLog``; ``write_log`` writes one
exactly.  Logs of a one-degree-of-freedom friction axis use "axis-log/1" (``load_axis_log``,
``write_axis_log``); ``emps_to_log`` and ``hsm150_to_log`` convert two public measured data sets
into it.  ``synthesize`` makes realistic synthetic gimbal logs from an experiment description;
``fit`` fits free parameters of a model plug-in (``identification.models``) with
Levenberg-Marquardt (optimistix) or optax, with Gauss-Newton error bars.
"""

from . import models
from ._axislog import AXIS_LOG_FORMAT, AxisLog, cut_axis_log, is_axis_log, load_axis_log, write_axis_log
from ._experiment import ExperimentError, experiment_from_log, experiment_inputs, load_experiment
from ._fit import DEFAULT_FREE, FitOptions, FitResult, Problem, fit, multistart, result_document, write_result
from ._logs import GimbalLog, LogError, LogWarning, file_sha256, load_log, load_logs, write_log
from ._readers import emps_to_log, hsm150_to_log
from ._validate import validate_axis
from ._synthesize import synthesize
from ._transform import FitSpecError, ParameterTransform
from .models import AxisFitModel, FitModel, SGCMGFitModel, model_for_logs

__all__ = [
    "AXIS_LOG_FORMAT", "AxisFitModel", "AxisLog", "DEFAULT_FREE", "ExperimentError", "FitModel", "FitOptions",
    "FitResult", "FitSpecError", "GimbalLog", "LogError", "LogWarning", "ParameterTransform", "Problem",
    "SGCMGFitModel", "cut_axis_log", "emps_to_log", "experiment_from_log", "experiment_inputs", "file_sha256", "fit",
    "hsm150_to_log", "is_axis_log", "load_axis_log", "load_experiment", "load_log", "load_logs", "model_for_logs",
    "models", "multistart", "result_document", "synthesize", "validate_axis", "write_axis_log", "write_log",
    "write_result",
]
