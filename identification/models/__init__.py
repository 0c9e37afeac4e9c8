"""Model plug-ins of the fitter: the family of interchangeable models one can fit to logs.

``ParameterSpace`` is a named parameter space (what ``ParameterTransform`` needs) and ``FitModel``
the plug-in interface that extends it (``_base``); ``SGCMGFitModel`` fits the coupled gimbal model to
"sgcmg-log/1" logs, ``AxisFitModel`` a one-degree-of-freedom friction axis to "axis-log/1" logs.
``model_for_logs`` picks the plug-in a set of logs calls for.
"""

from .._errors import FitSpecError
from ..logs._axislog import AxisLog
from ._axis import AxisFitModel, reconstructed_disturbance, validate_axis
from ._base import FitModel, LogData, ParameterSpace
from ._sgcmg import SGCMGFitModel


def model_for_logs(logs, *, friction: str | None = None) -> FitModel:
    """The plug-in for ``logs``: ``SGCMGFitModel`` for gimbal logs, ``AxisFitModel`` for axis logs.

    Args:
        logs: the loaded logs (all gimbal or all axis logs).
        friction: for axis logs, the friction law (default "coulomb"); for gimbal logs it must be None.

    Returns:
        The ``FitModel`` (for axis logs open- or closed-loop as the logs are).

    Raises:
        FitSpecError: mixed gimbal and axis logs, mixed open- and closed-loop axis logs, or
            ``friction`` given for gimbal logs.
    """
    kinds = {isinstance(lg, AxisLog) for lg in logs}
    if len(kinds) > 1:
        raise FitSpecError("the logs mix gimbal (sgcmg-log/1) and axis (axis-log/1) logs. Fix: fit them separately")
    if kinds == {True}:
        loops = {lg.closed_loop for lg in logs}
        if len(loops) > 1:
            raise FitSpecError("the axis logs mix open-loop and closed-loop records. Fix: fit them separately")
        return AxisFitModel(friction or "coulomb", closed_loop=loops.pop())
    if friction is not None:
        raise FitSpecError(
            f"friction={friction!r} applies to axis logs; the gimbal model's friction is LuGre "
            "(choose its form with sgcmg_jax.SGCMGModel)"
        )
    return SGCMGFitModel()


__all__ = [
    "AxisFitModel",
    "FitModel",
    "LogData",
    "ParameterSpace",
    "SGCMGFitModel",
    "model_for_logs",
    "reconstructed_disturbance",
    "validate_axis",
]
