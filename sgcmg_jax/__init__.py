"""sgcmg_jax: differentiable model of an ultrasonic-motor-driven single-gimbal CMG (physics only).

The public API is what this module re-exports; the ``_``-modules are private, one concept each:
``_params`` (parameter PyTrees, Tables 1-2), ``_elliptic`` and ``_bearing`` (Hertz contact,
Eqs. 10-24), ``_flywheel`` (rocking and gyroscopic coupling, Eqs. 2-9, 23-25), ``_usm`` (stator wave
speed, Eq. 29), ``_friction`` (LuGre, Eqs. 26-33), ``_inputs`` (signals), ``_model`` (coupled vector
field), ``_simulate`` (diffrax), ``_campbell`` (Fig. 10-12 maps), ``_analysis`` (trajectory
figures), ``_sweep`` (batched, chunked, sharded sweeps), ``_axis`` (a 1-DOF friction axis built
from the same LuGre element, for measured drives such as EMPS and HSM150).  It knows nothing of logs or
fitting (that is ``identification``).
"""

import jax as _jax

# Micro-vibrations are ~1e-6 rad: the physics needs float64.
_jax.config.update("jax_enable_x64", True)

from ._analysis import (  # noqa: E402
    amplitude_spectrum,
    fluctuation_amplitude,
    fluctuation_std,
    harmonic_amplitudes,
    settling_time,
    stable_window,
    stiffness_statistics,
    transient_length,
)
from ._axis import (  # noqa: E402
    AXIS_FRICTION,
    AXIS_PARAMETER_UNITS,
    AXIS_STATE_NAMES,
    AxisInputs,
    AxisModel,
    AxisParams,
    AxisTrajectory,
    PDLoop,
    axis_friction,
    axis_input_force,
    axis_params_from_dict,
    axis_params_ok,
    axis_params_to_dict,
    axis_vector_field,
    check_axis_params,
    set_axis_params,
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
from ._campbell import campbell, rotational_stiffness_map  # noqa: E402
from ._elliptic import ellipe, ellipk  # noqa: E402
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
from ._inputs import Inputs, InputError, Signal, SpeedLoop, check_inputs  # noqa: E402
from ._io import atomic_write_bytes, atomic_write_text  # noqa: E402
from ._model import (  # noqa: E402
    N_STATE,
    STATE_NAMES,
    STATE_UNITS,
    ModelArgs,
    SGCMGModel,
    derived_outputs,
    make_args,
    normal_model,
    vector_field,
)
from ._params import (  # noqa: E402
    PARAMETER_UNITS,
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
    parameter_names,
    params_from_dict,
    params_ok,
    params_to_dict,
    paper_params,
    resolve_name,
    save_params,
    set_params,
)
from ._simulate import (  # noqa: E402
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    SimulationError,
    Trajectory,
    default_solver,
    describe_failure,
    initial_state,
    simulate,
    steady_initial_state,
    trajectory_outputs,
)
from ._sweep import SweepResult, sweep  # noqa: E402
from ._usm import stator_wave_speed  # noqa: E402

__version__ = "0.1.0"
