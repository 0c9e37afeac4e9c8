"""Design by gradient, on top of ``sgcmg_jax`` and ``identification``.

Two families of study, both differentiating the simulator end to end:

- **hardware design studies** (bearing geometry, preload, damping, drive settings, loop gains):
  a scalar objective computed from simulations with ``sgcmg_jax``'s analysis functions, minimised
  over bounded design variables; also the calibration of the paper's unstated parameters to the
  paper's figures;
- **experiment design**: the Fisher information of a planned experiment, computed with the
  fitter's own Jacobian, and the drive schedule that maximises it.

Bounds go through ``identification.ParameterTransform`` (the project's one constraint layer).
This package knows nothing of the command line; ``sgcmg design`` and ``sgcmg design-experiment``
are faces on top of it.
"""

from ._calibration import (
    CALIBRATION_BOUNDS,
    CalibrationResult,
    CalibrationSpace,
    apply_values,
    calibrate,
    calibration_residuals,
    default_unknowns,
    evaluate_targets,
)
from ._experiment_design import (
    CRITERIA,
    Block,
    DesignResult,
    DesignSpace,
    Schedule,
    ScheduleLimits,
    criterion_value,
    optimise_design,
    predicted_rates,
)
from ._objective import AGGREGATES, METRICS, SMOOTH_AMPLITUDE_TEMPERATURE, DesignError, Objective
from ._optimise import FunctionStudy, OptimResult, optimise, round_integers
from ._request import DesignRequest, load_design_request, parse_design_request
from ._ruggedness import PATH_RESOLUTION, PATH_RUGGEDNESS_DEFINITION, path_ruggedness, slope_sign_changes
from ._sensitivity import sensitivities
from ._speed_noise import DEFAULT_SPEED_RESOLUTION_RPM, SpeedNoiseCovariance, speed_noise_covariance
from ._study import (
    DRIVE_VARIABLES,
    Drive,
    Evaluation,
    OperatingPoint,
    Simulation,
    Study,
    Variable,
    variable_unit,
)
from ._studyfile import STUDY_FORMAT, load_study, parse_study
from ._switching import DEFAULT_SWITCH_WIDTH_S, LBFGSResult, SwitchingSchedule, lbfgs_objective, optimise_lbfgs
from ._targets import (
    PAPER_TARGETS,
    SETUPS,
    CalibrationPoint,
    CalibrationSettings,
    Setup,
    Structure,
    Target,
    simulate_setups,
    smooth_settling_time,
    smooth_transient_length,
    target_values,
)

__all__: list[str] = [
    # hardware design studies
    "Objective",
    "METRICS",
    "SMOOTH_AMPLITUDE_TEMPERATURE",
    "AGGREGATES",
    "DesignError",
    "Study",
    "FunctionStudy",
    "Variable",
    "OperatingPoint",
    "Drive",
    "Simulation",
    "DRIVE_VARIABLES",
    "variable_unit",
    "Evaluation",
    "OptimResult",
    "optimise",
    "round_integers",
    "path_ruggedness",
    "PATH_RUGGEDNESS_DEFINITION",
    "PATH_RESOLUTION",
    "slope_sign_changes",
    "sensitivities",
    "STUDY_FORMAT",
    "DesignRequest",
    "load_design_request",
    "parse_design_request",
    "load_study",
    "parse_study",
    # calibration to the paper's figures
    "PAPER_TARGETS",
    "SETUPS",
    "Target",
    "Setup",
    "Structure",
    "CalibrationPoint",
    "CalibrationSettings",
    "CalibrationSpace",
    "CalibrationResult",
    "CALIBRATION_BOUNDS",
    "simulate_setups",
    "target_values",
    "smooth_transient_length",
    "smooth_settling_time",
    "calibration_residuals",
    "evaluate_targets",
    "default_unknowns",
    "calibrate",
    "apply_values",
    # experiment design
    "CRITERIA",
    "Block",
    "DesignResult",
    "DesignSpace",
    "Schedule",
    "SwitchingSchedule",
    "predicted_rates",
    "optimise_lbfgs",
    "lbfgs_objective",
    "LBFGSResult",
    "DEFAULT_SWITCH_WIDTH_S",
    "speed_noise_covariance",
    "SpeedNoiseCovariance",
    "DEFAULT_SPEED_RESOLUTION_RPM",
    "ScheduleLimits",
    "criterion_value",
    "optimise_design",
]
