"""sgcmg_jax: differentiable model of an ultrasonic-motor-driven single-gimbal CMG (physics only).

The public API is ``__all__`` below, grouped by concept; the ``_``-modules are private, one concept
each: ``_fields`` (float64 fields that declare unit and bounds), ``_params`` (parameter PyTrees,
Tables 1-2, and the generic get/set/check of any parameter PyTree), ``_elliptic`` and ``_bearing``
(Hertz contact, Eqs. 10-24), ``_flywheel`` (rocking and gyroscopic coupling, Eqs. 2-9, 23-25),
``_usm`` (stator wave speed, Eq. 29), ``_friction`` (LuGre, Eqs. 26-33), ``_inputs`` (signals),
``_model`` (coupled vector field), ``_simulate`` (diffrax), ``_campbell`` (Fig. 10-12 maps),
``_analysis`` (trajectory figures), ``_sweep`` (batched, chunked, sharded sweeps), ``_axis`` (a 1-DOF
friction axis built from the same LuGre element, for measured drives such as EMPS and HSM150),
``_sampled`` (sampled-data control: velocity estimators, the sampled loop, the zero-order hold).  It
knows nothing of logs or fitting (that is ``identification``).
"""

import jax as _jax

from ._devices import DeviceSettings, configure_cpu_devices
from ._runtime import RuntimeSettings, configure_runtime, runtime_settings

# Before any array exists: every solver loop compiled from here on is one kernel on a CPU
# (_runtime.py; SGCMG_FUSED_LOOP=0: off), and JAX gets one CPU device per core (_devices.py;
# SGCMG_DEVICES=1: one device).
runtime_settings()

# Micro-vibrations are ~1e-6 rad: the physics needs float64.
_jax.config.update("jax_enable_x64", True)

from ._analysis import (  # noqa: E402
    amplitude_spectrum,
    fluctuation_amplitude,
    fluctuation_std,
    harmonic_amplitudes,
    settling_time,
    smooth_fluctuation_amplitude,
    stable_window,
    stiffness_statistics,
    transient_length,
)
from ._axis import (  # noqa: E402
    AXIS_FRICTION,
    AXIS_STATE_NAMES,
    AxisInputs,
    AxisModel,
    AxisParams,
    AxisTrajectory,
    PDLoop,
    simulate_axis,
)
from ._bearing import (  # noqa: E402
    HertzContact,
    bearing_gamma,
    contact_constants,
    curvature_differences,
    curvature_sums,
    deflection_coefficient,
    gyroscopic_radial_load,
    radial_stiffness,
    rotational_stiffness,
    solve_ellipticity,
)
from ._calibrated import calibrated_choices, calibrated_params, calibrated_record  # noqa: E402
from ._campbell import campbell, rotational_stiffness_map  # noqa: E402
from ._fields import Bounds, UnknownParameterError  # noqa: E402
from ._flywheel import (  # noqa: E402
    gimbal_disturbance_torque,
    rocking_acceleration,
    synchronous_amplitude,
    synchronous_state,
    unbalance_torque,
    whirl_decay_rates,
    whirl_frequencies,
)
from ._friction import (  # noqa: E402
    lugre_force,
    lugre_state_rate,
    quasistatic_force,
    smooth_abs,
    smooth_sign,
    steady_state_force,
    stribeck_curve,
    taylor_force,
)
from ._friction_laws import (  # noqa: E402
    FRICTION_LAWS,
    ContactCoefficients,
    Coulomb,
    FrictionLaw,
    LuGre,
    NoFriction,
    QuasiStatic,
    Stribeck,
    Taylor,
    contact_coefficients,
    friction_law,
)
from ._inputs import InputError, Inputs, Signal, SpeedLoop, check_inputs, stackable_inputs  # noqa: E402
from ._io import atomic_write_bytes, atomic_write_json, atomic_write_text  # noqa: E402
from ._model import (  # noqa: E402
    GIMBAL_FRICTION,
    GIMBAL_TOLERANCE_SCALE,
    STATE_NAMES,
    STATE_SCALE,
    STATE_UNITS,
    SGCMGModel,
    derived_outputs,
    make_args,
    normal_model,
    vector_field,
)
from ._params import (  # noqa: E402
    BearingParams,
    FlywheelParams,
    FrictionParams,
    GimbalParams,
    ParameterError,
    SGCMGParams,
    USMParams,
    check_params,
    get_param,
    load_params,
    paper_params,
    parameter_bounds,
    parameter_names,
    parameter_units,
    params_from_dict,
    params_ok,
    params_to_dict,
    resolve_name,
    save_params,
    set_params,
)
from ._sampled import (  # noqa: E402
    VELOCITY_ESTIMATORS,
    AbstractVelocityEstimator,
    BackwardDifference,
    FilteredDerivative,
    SampledPDLoop,
    SampledVelocity,
    TwoSampleDifference,
    estimate_velocity,
    simulate_sampled,
    velocity_estimator,
)
from ._sampled_gimbal import SampledSpeedLoop, simulate_sampled_speed_loop  # noqa: E402
from ._sensitivity import ErrorControlledForward  # noqa: E402
from ._settings import DEFAULT_ATOL, DEFAULT_MAX_STEPS, DEFAULT_RTOL, SolverOptions, SolverSettings  # noqa: E402
from ._simulate import (  # noqa: E402
    REVERSE_CHECKPOINTS,
    SimulationError,
    Trajectory,
    check_tolerance_scale,
    default_solver,
    describe_failure,
    frozen_rms_norm,
    initial_state,
    reverse_adjoint,
    simulate,
    steady_initial_state,
    trajectory_outputs,
)
from ._sweep import SweepResult, sweep  # noqa: E402
from ._usm import stator_wave_speed  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    # parameters: PyTrees (SI units, Tables 1-2) and the generic functions on any parameter PyTree
    "SGCMGParams",
    "FlywheelParams",
    "BearingParams",
    "GimbalParams",
    "USMParams",
    "FrictionParams",
    "paper_params",
    "calibrated_params",
    "calibrated_choices",
    "calibrated_record",
    "ParameterError",
    "UnknownParameterError",
    "Bounds",
    "get_param",
    "set_params",
    "params_to_dict",
    "params_from_dict",
    "resolve_name",
    "parameter_names",
    "parameter_units",
    "parameter_bounds",
    "check_params",
    "params_ok",
    "load_params",
    "save_params",
    # bearing: Hertz contact and stiffness (Eqs. 10-24)
    "HertzContact",
    "bearing_gamma",
    "curvature_sums",
    "curvature_differences",
    "solve_ellipticity",
    "contact_constants",
    "deflection_coefficient",
    "gyroscopic_radial_load",
    "radial_stiffness",
    "rotational_stiffness",
    "rotational_stiffness_map",
    # flywheel: rocking and gyroscopic coupling (Eqs. 2-9, 23-25)
    "unbalance_torque",
    "rocking_acceleration",
    "gimbal_disturbance_torque",
    "synchronous_amplitude",
    "synchronous_state",
    "whirl_frequencies",
    "whirl_decay_rates",
    "campbell",
    # USM and friction (Eqs. 26-33)
    "stator_wave_speed",
    "smooth_abs",
    "smooth_sign",
    "stribeck_curve",
    "lugre_state_rate",
    "lugre_force",
    "quasistatic_force",
    "taylor_force",
    "steady_state_force",
    # friction laws as types, one registry (the gimbal's and the axis's)
    "FrictionLaw",
    "GIMBAL_FRICTION",
    "NoFriction",
    "Coulomb",
    "Stribeck",
    "QuasiStatic",
    "Taylor",
    "LuGre",
    "FRICTION_LAWS",
    "friction_law",
    "ContactCoefficients",
    "contact_coefficients",
    # inputs
    "Inputs",
    "Signal",
    "SpeedLoop",
    "InputError",
    "check_inputs",
    "stackable_inputs",
    # model: the coupled vector field (for one's own integrator: make_args, vector_field)
    "SGCMGModel",
    "normal_model",
    "STATE_NAMES",
    "STATE_SCALE",
    "GIMBAL_TOLERANCE_SCALE",
    "STATE_UNITS",
    "make_args",
    "vector_field",
    "derived_outputs",
    # simulate
    "simulate",
    "check_tolerance_scale",
    "Trajectory",
    "SimulationError",
    "initial_state",
    "steady_initial_state",
    "default_solver",
    "frozen_rms_norm",
    "reverse_adjoint",
    "ErrorControlledForward",
    "trajectory_outputs",
    "describe_failure",
    "SolverSettings",
    "SolverOptions",
    "DEFAULT_RTOL",
    "DEFAULT_ATOL",
    "DEFAULT_MAX_STEPS",
    "REVERSE_CHECKPOINTS",
    # sweep
    "sweep",
    "SweepResult",
    # analysis of trajectories
    "stable_window",
    "transient_length",
    "settling_time",
    "stiffness_statistics",
    "fluctuation_amplitude",
    "smooth_fluctuation_amplitude",
    "fluctuation_std",
    "harmonic_amplitudes",
    "amplitude_spectrum",
    # axis: the 1-DOF friction axis (parameters through the generic functions above)
    "AxisParams",
    "AxisModel",
    "AxisInputs",
    "PDLoop",
    "AxisTrajectory",
    "AXIS_FRICTION",
    "AXIS_STATE_NAMES",
    "simulate_axis",
    # sampled-data control: a discrete controller, zero-order hold, a continuous plant
    "SampledPDLoop",
    "AbstractVelocityEstimator",
    "SampledVelocity",
    "BackwardDifference",
    "TwoSampleDifference",
    "FilteredDerivative",
    "VELOCITY_ESTIMATORS",
    "velocity_estimator",
    "estimate_velocity",
    "simulate_sampled",
    "SampledSpeedLoop",
    "simulate_sampled_speed_loop",
    # runtime: the fused CPU loop and the CPU devices set up at import (_runtime.py, _devices.py)
    "runtime_settings",
    "configure_runtime",
    "RuntimeSettings",
    "configure_cpu_devices",
    "DeviceSettings",
    # I/O
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write_json",
]
