"""The covariance of a fit whose logged flywheel speed carries a resolution error (issue 31.3).

The fitter takes the logged flywheel speed as a known input (``Signal.linear`` through the
samples).  A speed logged to a resolution d (the synthesizer's hall sensor: d = 0.1 rpm) differs
from the speed the flywheel ran at by e_k, uniform on [-d/2, d/2].  Two cases:

* a log with speed ripple (``measurement.speed_ripple_fraction`` > 0): the BLDC speed noise, r/4 of
  the speed (0.75 rpm at 3000 rpm for r = 0.1 %), dithers the rounding, so e_k is white, variance
  d^2 / 12 per sample (this assumes that noise exceeds d);
* a log without ripple: the logged speed is constant over each run of constant nominal speed, so
  e is one offset per run, variance d^2 / 12.

The encoder angle sees the integral of that error (the flywheel's phase drifts, and the rocking it
drives moves the gimbal), which is coloured, so it raises the spread of the fitted values far more
than the residual's variance, and the white-noise bound misses it.

To first order the fit's error is delta = -A^-1 J^T (n + G e), with J = d r / d (ln x, phases)
the fitter's Jacobian (``identification.information_matrix``'s), A = J^T J, n the encoder's
white noise (variance s^2 per sample) and G = d r / d Omega_k the residual's sensitivity to each
logged speed sample.  Its covariance is the sandwich

    C = A^-1 (s^2 A + d^2 / 12 M M^T) A^-1,      M = J^T G (white) or J^T G P (offsets),

summed over the logs (each log's nuisance phase its own column); P (n, runs) sums the samples of
each run of constant nominal speed.  M is computed by reverse-mode
products (one per column of J: r's vector-Jacobian product with respect to the speed samples),
never forming G.  With d = 0 (and one s) C is the Cramer-Rao bound s^2 A^-1.  C is the
covariance of the fit as it is run (least squares taking the logged speed as exact), not a lower
bound: a fit that modelled the speed error could do better.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import identification as idf
import sgcmg_jax as sj

__all__ = ["DEFAULT_SPEED_RESOLUTION_RPM", "SpeedNoiseCovariance", "speed_noise_covariance"]

DEFAULT_SPEED_RESOLUTION_RPM = 0.1
"""The logged flywheel speed's resolution (rpm) that ``identification.synthesize`` writes (its
hall sensor; the sidecar's ``x_generator.hall_resolution_rpm``)."""


@dataclasses.dataclass(frozen=True)
class SpeedNoiseCovariance:
    """The first-order covariance of the fitted ln x with the logged speed's resolution error.

    Attributes:
        names: the free parameters, p of them.
        values: the parameter values (SI) it was computed at, shape (p,).
        covariance: the sandwich C of ln x (relative units), shape (p, p).
        white_covariance: the same with d = 0, the encoder's white noise alone: with one noise
            level s over the logs the Cramer-Rao bound s^2 A^-1 (``identification.information_matrix``'s
            ``covariance``), shape (p, p).
        speed_part: the logged-speed term A^-1 (d^2 / 12 M M^T) A^-1 alone, shape (p, p).
        resolution_rpm: d (rpm).
        labels: the logs' labels.
    """

    names: list[str]
    values: np.ndarray
    covariance: np.ndarray
    white_covariance: np.ndarray
    speed_part: np.ndarray
    resolution_rpm: float
    labels: list[str]

    @property
    def sd_relative(self) -> np.ndarray:
        """The standard deviation of each fitted ln x (0.01 = 1 %), shape (p,)."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def crlb_relative(self) -> np.ndarray:
        """The white-noise bound's standard deviations (``Information.crlb_relative``), shape (p,)."""
        return np.sqrt(np.diag(self.white_covariance))

    @property
    def ratio(self) -> np.ndarray:
        """``sd_relative / crlb_relative``: how far the speed error widens each bound, shape (p,)."""
        return self.sd_relative / self.crlb_relative


def _speed_samples(inputs: sj.Inputs, ts: np.ndarray) -> np.ndarray:
    """The flywheel speed (rpm) of ``inputs`` at the sample times ``ts``."""
    sig = inputs.flywheel_speed_rpm
    return np.asarray(jax.vmap(sig)(jnp.asarray(ts)))


def _per_run(m: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """The columns of ``m`` summed over each run of equal consecutive values of ``omega``."""
    starts = np.flatnonzero(np.concatenate([[True], omega[1:] != omega[:-1]]))
    return np.add.reduceat(m, starts, axis=1)


def speed_noise_covariance(
    experiments: Sequence[Any] | Any,
    free: Sequence[str] | None = None,
    params=None,
    *,
    resolution_rpm: float = DEFAULT_SPEED_RESOLUTION_RPM,
    options: idf.FitOptions | None = None,
) -> SpeedNoiseCovariance:
    """The covariance of the fitted ln x of ``free`` from planned experiments whose logged
    flywheel speed has resolution ``resolution_rpm`` (the module docstring's sandwich).

    Args:
        experiments: one experiment description or a list (dicts or JSON file paths,
            ``docs/experiments.md``), as ``identification.information_matrix`` takes them.
        free: the free parameter names (default: the gimbal model's six).
        params: the ``SGCMGParams`` (SI) it is computed at (default: the paper's).
        resolution_rpm: the logged speed's resolution d (rpm), >= 0; its error is uniform on
            [-d/2, d/2], white in a log with speed ripple, one offset per run of constant speed
            in one without (default 0.1, the synthesizer's).
        options: ``FitOptions`` of the solves (default ``FitOptions()``).

    Returns:
        ``SpeedNoiseCovariance``.

    Raises:
        ValueError: a resolution that is negative or not finite.
        FitSpecError: an experiment that cannot be simulated at ``params``; and as
            ``identification.information_matrix`` (no experiments, a planned mount, ...).
        ExperimentError, sgcmg_jax.UnknownParameterError: as ``identification.information_matrix``.
    """
    if not (math.isfinite(resolution_rpm) and resolution_rpm >= 0.0):
        raise ValueError(f"resolution_rpm {resolution_rpm!r}: give the logged speed's resolution in rpm, >= 0")
    if isinstance(experiments, (str, dict)) or hasattr(experiments, "__fspath__"):
        experiments = [experiments]
    im = idf.InformationModel(list(experiments), free, params, options=options)
    sigma = [idf.measurement_sigma(d.log) for d in im.datas]  # rad
    fw = im.problem
    p, n_logs = fw.n_phys, fw.n_logs
    # the fitter's forward-mode Jacobian at the planned values, in ln x (as information_matrix)
    phases = [float(d.log["initial"]["spin_angle_rad"]) for d in im.datas]
    _r, jac_p, jac_n = im.planned_jacobian()
    jac = np.concatenate([jac_p, jac_n], axis=1)
    scale = fw.scales[im.channel]
    # the same residuals in reverse mode (diffrax's forward-mode adjoint cannot be transposed)
    rv = idf.Problem(im.datas, list(im.names), fw.base, None, options, kind="levels", forward=False, model=fw.model)
    params_at = rv.model.set_params(rv.base, dict(zip(im.names, im.values.tolist())))
    offs = np.cumsum([0] + fw.n_per_log)
    size = p + n_logs
    a = np.zeros((size, size))
    white = np.zeros((size, size))
    speed = np.zeros((size, size))
    for i, data in enumerate(rv.datas):
        cols = list(range(p)) + [p + i]
        ji = jac[offs[i] : offs[i + 1]][:, cols]
        sub = np.ix_(cols, cols)
        a[sub] += ji.T @ ji
        white[sub] += sigma[i] ** 2 * ji.T @ ji
        if resolution_rpm == 0.0:
            continue
        ts = jnp.asarray(data.ts)
        omega0 = jnp.asarray(_speed_samples(data.inputs, data.ts))
        targets = {im.channel: jnp.zeros_like(ts)}
        nuis = jnp.asarray([phases[i]])

        def residual(e, data=data, ts=ts, omega0=omega0, targets=targets, nuis=nuis):
            inputs = eqx.tree_at(lambda x: x.flywheel_speed_rpm, data.inputs, sj.Signal.linear(ts, omega0 + e))
            r, _ok = rv.log_residuals(params_at, inputs, ts, targets, jnp.asarray(data.init), nuis)
            return r * scale  # rad

        _, vjp = jax.vjp(residual, jnp.zeros_like(omega0))
        m = np.stack([np.asarray(vjp(jnp.asarray(c))[0]) for c in ji.T])  # (p + 1, n): J^T G
        if not np.all(np.isfinite(m)):
            raise idf.FitSpecError(
                f"experiment {data.label!r}: the reverse-mode solve for the speed sensitivity failed. "
                "Fix: check its drive and duration with sgcmg simulate, or pass looser options"
            )
        if data.log["measurement"]["speed_ripple_fraction"] == 0.0:
            m = _per_run(m, np.asarray(omega0))  # (p + 1, runs): one offset per constant run
        speed[sub] += resolution_rpm**2 / 12.0 * m @ m.T
    a_inv = np.linalg.inv(a)
    cw, cs = a_inv @ white @ a_inv, a_inv @ speed @ a_inv
    return SpeedNoiseCovariance(
        names=list(im.names),
        values=im.values,
        covariance=(cw + cs)[:p, :p],
        white_covariance=cw[:p, :p],
        speed_part=cs[:p, :p],
        resolution_rpm=float(resolution_rpm),
        labels=[d.label for d in im.datas],
    )
