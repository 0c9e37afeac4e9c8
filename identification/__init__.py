"""Identification of friction and stiffness parameters from encoder logs.

Builds on ``sgcmg_jax``'s public API only.  ``load_log`` / ``load_axis_log`` validate a gimbal
("sgcmg-log/1") or friction-axis ("axis-log/1") log (docs/log_format.md), ``synthesize`` makes
realistic synthetic gimbal logs from an experiment description, and ``fit`` fits the free
parameters of a model plug-in with Levenberg-Marquardt (optimistix) or optax, with Gauss-Newton
error bars; ``information_matrix`` and ``crlb`` bound what a planned experiment can determine.
``csv_to_log`` imports a DAQ's CSV export (through a ``CsvMapping`` of columns and units) as a
gimbal log, with a report of what it assumed.

Three rooms (subpackages, private modules inside), the plug-ins, and what they share:

- ``logs/``: ``_logio`` (the I/O core both formats share: errors, files, CSV cells), ``_sidecar``
  (the JSON sidecar), ``_gimbal_rules``, ``_gimbal_units`` and ``_gimballog`` (the gimbal format:
  columns and schema, plausibility checks, loader and writer), ``_axislog`` (the axis format),
  ``_load`` (``load_logs`` through the format registry ``LOG_LOADERS``), ``_readers`` (EMPS and
  HSM150 to axis logs), ``_csv*`` (a DAQ's CSV export to a gimbal log);
- ``experiments/``: ``_description`` (experiment descriptions: schema, validation, loading),
  ``_experiment`` (descriptions to ``sgcmg_jax.Inputs``), ``_synthesize`` (simulate and measure
  like the bench), ``_mount`` (the test stand's flexible mount as a measurement model);
- ``fitting/``: ``_transform`` (the one constraint layer), ``_problem`` (residuals),
  ``_optimisers`` (``AbstractRunner``: LM, L-BFGS, Adam, chunk by chunk), ``_fit`` (stages,
  checkpoints, resume), ``_uncertainty`` (covariance, identifiability), ``_intervals`` (Wald
  intervals, which one is reported), ``_curvature`` (does the information change within an
  interval), ``_profile`` (profile likelihood), ``_diagnostics`` (residual diagnostics),
  ``_result`` (``FitResult``, fit.json), ``_information`` (Fisher information, Cramer-Rao bounds);
- ``models/``: the plug-ins (``_base``: ``ParameterSpace`` and ``FitModel``; ``_sgcmg``: the
  gimbal; ``_axis``: a friction axis);
- shared: ``_schema`` (the one schema layer of every JSON input), ``_options`` (``FitOptions``),
  ``_errors`` (``FitSpecError``); ``_idim`` (the EMPS benchmark's IDIM-LS estimator, on the logs).

Which room may import which is guarded by ``tests/test_architecture.py``: logs know no experiment,
model or fit; experiments read logs; the plug-ins build on both; the fitter drives the plug-ins.
"""

from . import models
from ._errors import FitSpecError
from ._idim import IdimResult, IdimSettings, idim_document, idim_ls, write_idim_result
from ._options import FitOptions
from ._schema import DuplicateKey, check_keys, nearest, number_problem, number_text, strict_loads
from ._schema import Key as SchemaKey
from ._schema import Style as SchemaStyle
from .experiments._experiment import (
    ExperimentError,
    experiment_from_log,
    experiment_initial_state,
    experiment_inputs,
    experiment_times,
    initial_state_from_log,
    load_experiment,
    parse_experiment,
    true_flywheel_speed,
)
from .experiments._mount import MountParams, mount_reading
from .experiments._synthesize import mount_response, synthesize
from .fitting._diagnostics import diagnostic_lines, residual_diagnostics
from .fitting._fit import fit, multistart
from .fitting._information import (
    Information,
    InformationModel,
    crlb,
    information_matrix,
    measurement_sigma,
    planned_data,
)
from .fitting._problem import Problem
from .fitting._profile import Profile, flagged_parameters, profile
from .fitting._result import ChannelFit, FitResult, LogFit, result_document, write_result
from .fitting._transform import ParameterTransform
from .logs._axislog import AXIS_LOG_FORMAT, AxisLog, cut_axis_log, is_axis_log, load_axis_log, write_axis_log
from .logs._csvimport import CsvImport, CsvMapping, csv_to_log, load_csv_mapping
from .logs._gimballog import GimbalLog, load_log, write_log
from .logs._load import LOG_LOADERS, load_logs, register_log_format
from .logs._logio import LogError, LogWarning, file_sha256
from .logs._readers import emps_to_log, hsm150_to_log
from .models import (
    AxisFitModel,
    FitModel,
    ParameterSpace,
    SGCMGFitModel,
    model_for_logs,
    validate_axis,
)

__all__ = [
    # logs: reading, writing, converting
    "GimbalLog",
    "AxisLog",
    "AXIS_LOG_FORMAT",
    "load_log",
    "load_logs",
    "register_log_format",
    "LOG_LOADERS",
    "load_axis_log",
    "is_axis_log",
    "write_log",
    "write_axis_log",
    "cut_axis_log",
    "emps_to_log",
    "hsm150_to_log",
    "csv_to_log",
    "CsvMapping",
    "CsvImport",
    "load_csv_mapping",
    "file_sha256",
    # experiments and synthetic data
    "load_experiment",
    "SchemaKey",
    "DuplicateKey",
    "SchemaStyle",
    "check_keys",
    "nearest",
    "number_problem",
    "number_text",
    "strict_loads",
    "parse_experiment",
    "experiment_inputs",
    "experiment_times",
    "experiment_initial_state",
    "experiment_from_log",
    "initial_state_from_log",
    "true_flywheel_speed",
    "synthesize",
    "mount_response",
    # fitting
    "fit",
    "multistart",
    "profile",
    "flagged_parameters",
    "Profile",
    "FitOptions",
    "FitResult",
    "LogFit",
    "ChannelFit",
    "result_document",
    "write_result",
    "validate_axis",
    # the EMPS benchmark's inverse-model least squares (identification/_idim.py)
    "idim_ls",
    "IdimSettings",
    "IdimResult",
    "idim_document",
    "write_idim_result",
    "residual_diagnostics",
    "diagnostic_lines",
    "MountParams",
    "mount_reading",
    # experiment design: information and Cramer-Rao bounds of planned experiments
    "information_matrix",
    "crlb",
    "Information",
    "InformationModel",
    "measurement_sigma",
    "planned_data",
    # model plug-ins and the layers a fit is made of
    "models",
    "ParameterSpace",
    "FitModel",
    "SGCMGFitModel",
    "AxisFitModel",
    "model_for_logs",
    "Problem",
    "ParameterTransform",
    # errors and warnings
    "LogError",
    "LogWarning",
    "ExperimentError",
    "FitSpecError",
]
