"""Fisher information and Cramer-Rao bounds of planned experiments (no data needed).

For an experiment description (``docs/experiments.md``) the fitter's residual of the encoder angle
(``Problem.log_residuals``: the model plug-in's prediction with its offset profiled out, one
residual unit per encoder count) is differentiated in forward mode with respect to the free parameters and the
log's nuisances, at the parameter values the experiment is planned for.  With white measurement
noise of variance s^2 the information of one log is

    F = J^T J / s^2,      J[k, i] = d r_k / d ln x_i  (rad),      s^2 = angle_noise_rad^2 + q^2 / 12,

q = 2 pi / encoder_counts_per_rev the encoder's count: rounding to the nearest count adds an error
uniform on [-q/2, q/2] (variance q^2 / 12), treated as white noise independent of the angle noise
(good when the signal crosses many counts between samples; a gimbal at rest for long stretches
makes it optimistic).  Information adds over logs.  The per-log nuisance (the flywheel phase) is
eliminated by the Schur complement, F_eff = F_pp - F_pn F_nn^-1 F_np, which is the information left
for the parameters when the phase is fitted too; the encoder offset is profiled out in the
residual itself (its mean is removed), which is the same projection for a parameter that enters
linearly.  The Cramer-Rao bound is C = F_eff^-1: ``sqrt(C_ii)`` the smallest standard error of
ln x_i (relative units, 0.05 = 5 %) an unbiased fit of these experiments can reach; absolute
standard errors are x_i sqrt(C_ii).

Units: "relative" means per unit change of ln x (d/d ln x = x d/dx); "absolute" per unit of x.
The BLDC speed ripple and a flexible mount are disturbances the information does not model: the
planned inputs are the nominal ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitSpecError
from .._options import FitOptions
from ..experiments._experiment import _as_desc, _inputs, experiment_initial_state, experiment_times
from ..models import LogData, SGCMGFitModel
from ..models._sgcmg import measurement_sigma  # the gimbal's noise model, public here
from ._problem import Problem

__all__ = [
    "Information",
    "InformationModel",
    "measurement_sigma",
    "planned_data",
    "information_matrix",
    "crlb",
]


def planned_data(desc) -> LogData:
    """A description as the fitter's ``LogData`` with no measurement: the nominal inputs (no speed
    ripple), the sample times, zero targets (the Jacobian does not depend on them), one encoder
    count as the residual unit, the description's initial gimbal state.  ``log`` holds the
    normalized description.

    Args:
        desc: an experiment description (``docs/experiments.md``): a dict or the path of its JSON
            file.

    Returns:
        ``LogData``: ``ts`` (n,) (s), ``targets={"angle": zeros (n,)}``, ``scales={"angle": 2 pi /
        encoder_counts_per_rev}`` (rad), ``init`` (gimbal angle (rad), rate (rad/s)), ``inputs``,
        ``label`` and ``log`` (the normalized description).

    Raises:
        ExperimentError: a description that is not valid (naming the key and the fix).
        FitSpecError: a description read through a flexible mount (``measurement.mount_resonance_Hz``
            with ``mount_gain > 0``), whose information is not modelled.
    """
    d = _as_desc(desc)
    if d["measurement"]["mount_resonance_Hz"] is not None and d["measurement"]["mount_gain"] > 0:
        raise FitSpecError(
            f"experiment {d['label']!r}: the information of a log through a flexible mount is not "
            "modelled. Fix: drop measurement.mount_resonance_Hz from the planned experiment"
        )
    ts = experiment_times(d)
    y0 = np.asarray(experiment_initial_state(d))
    cpr = d["measurement"]["encoder_counts_per_rev"]
    return LogData(
        log=d,
        inputs=_inputs(d, None),
        ts=ts,
        targets={"angle": np.zeros(ts.size)},
        scales={"angle": 2 * math.pi / cpr},
        init=np.array([y0[5], y0[6]]),
        label=d["label"],
    )


@dataclasses.dataclass(frozen=True)
class Information:
    """The information of a set of planned experiments about the free parameters ``names``.

    Built by ``information_matrix``; ``covariance`` = F^-1, ``crlb_relative``, ``crlb``,
    ``fisher_absolute``, ``correlation`` and ``table()`` are derived from ``fisher``.

    Attributes:
        names: the free parameters, p of them, in the order of the matrices' rows.
        values: the parameter values (SI) it was computed at, shape (p,).
        fisher: the information in relative units (per unit ln x) with each log's nuisance
            eliminated (Schur complement), summed over the logs, shape (p, p).
        fisher_logs: the same per log, shape (n_logs, p, p).
        sigma: each log's noise SD (rad), shape (n_logs,).
        labels: the logs' labels, n_logs of them.
    """

    names: list[str]
    values: np.ndarray
    fisher: np.ndarray
    fisher_logs: np.ndarray
    sigma: np.ndarray
    labels: list[str]

    @property
    def covariance(self) -> np.ndarray:
        """The Cramer-Rao bound on the covariance of ln x (relative units), F^-1 (pinv: a singular
        direction gets a huge, not an infinite, variance)."""
        return np.linalg.pinv(self.fisher, rcond=1e-15, hermitian=True)

    @property
    def crlb_relative(self) -> np.ndarray:
        """sqrt(diag(F^-1)): the smallest standard error of ln x_i (0.05 = 5 %)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))

    @property
    def crlb(self) -> np.ndarray:
        """The smallest standard error of x_i (SI): x_i times ``crlb_relative``."""
        return np.abs(self.values) * self.crlb_relative

    @property
    def fisher_absolute(self) -> np.ndarray:
        """The information per unit of x: F_abs = D^-1 F D^-1, D = diag(x)."""
        return self.fisher / np.outer(self.values, self.values)

    @property
    def correlation(self) -> np.ndarray:
        c = self.covariance
        s = np.sqrt(np.clip(np.diag(c), 1e-300, None))
        return c / np.outer(s, s)

    def table(self) -> dict[str, dict[str, float]]:
        return {
            n: dict(value=float(self.values[i]), crlb=float(self.crlb[i]), crlb_relative=float(self.crlb_relative[i]))
            for i, n in enumerate(self.names)
        }


class InformationModel:
    """The traced core: the relative Jacobian and information of one log with inputs given as a
    PyTree, so that a design optimiser can differentiate the information with respect to the
    inputs.  Built on the fitter's ``Problem`` (its residual of one log: the same prediction,
    offset profiling and residual unit as the fit), for the free parameters ``free`` at ``params``.

    The Jacobian of other inputs of the same model is then ``jacobian(inputs, ts, init,
    nuisance)``.

    Args:
        template: experiment descriptions (dicts or file paths) whose logs fix the residual units
            and check the names.
        free: the free parameter names (default: the gimbal model's ``default_free``).
        params: the ``SGCMGParams`` the information is taken at (default: the model's
            ``default_base()``, the paper's set).
        model: the fit model; an ``SGCMGFitModel`` without the mount (default ``SGCMGFitModel()``).
        options: ``FitOptions`` of the underlying ``Problem`` (default ``FitOptions()``).

    Raises:
        FitSpecError: a model other than the gimbal's, or one with the mount; no template; a template
            read through a flexible mount (``planned_data``).
        sgcmg_jax.UnknownParameterError: a free name that names no parameter (a ``KeyError``
            listing the known names).
        ExperimentError: a template description that is not valid.
    """

    def __init__(
        self,
        template: Sequence,
        free: Sequence[str] | None = None,
        params=None,
        *,
        model: SGCMGFitModel | None = None,
        options: FitOptions | None = None,
    ):
        model = SGCMGFitModel() if model is None else model
        if not isinstance(model, SGCMGFitModel) or model.mount:
            raise FitSpecError("planned information is offered for the gimbal model without the mount only")
        params = model.default_base() if params is None else params
        datas = [planned_data(d) for d in template]
        names = list(model.default_free if free is None else free)
        # the fitter's residuals (levels: the angle itself, its offset profiled out), forward mode
        self.problem = Problem(datas, names, params, None, options, kind="levels", forward=True, model=model)
        self.names = self.problem.transform.names
        self.values = np.array([float(model.get_param(self.problem.base, n)) for n in self.names])
        self.datas = datas
        # the one measured channel (the gimbal's encoder angle), as the plug-in names it
        self.channel = self.problem.channels[0][0]

    def residuals(self, dlnx, nuisance, inputs, ts, init, scale):
        """The residual (rad) of one log at x = values * exp(dlnx), zero targets."""
        x = jnp.asarray(self.values) * jnp.exp(dlnx)
        params = self.problem.model.set_params(self.problem.base, dict(zip(self.names, x)))
        targets = {self.channel: jnp.zeros_like(ts)}
        r, _ok = self.problem.log_residuals(params, inputs, ts, targets, init, nuisance)
        return r * scale

    def jacobian(self, inputs, ts, init, nuisance):
        """(J_p, J_n, r): d r / d ln x (n_samples, p), d r / d nuisance (n_samples, 1) and the
        residual r itself (the simulated angle less its mean), all in rad."""
        p = len(self.names)
        scale = self.problem.scales[self.channel]

        def f(a, b):
            r = self.residuals(a, b, inputs, ts, init, scale)
            return r, r

        nu = jnp.atleast_1d(jnp.asarray(nuisance, jnp.float64))
        (jp, jn), r = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(jnp.zeros(p), nu)
        return jp, jn, r

    def planned_jacobian(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fitter's own Jacobian of the template logs at the planned values (``Problem``'s
        forward-mode ``value_and_jac_u``, as Levenberg-Marquardt takes it), carried from the fit's
        unconstrained variables u to ln x by the chain rule, J_lnx = J_u (d ln x / d u)^-1.

        Returns:
            (r, J_lnx, J_phase): the stacked residuals (rad), d r / d ln x (rad, n_samples x p) and
            d r / d flywheel phase (rad per rad, n_samples x n_logs: each log's own column).

        Raises:
            FitSpecError: a log that cannot be simulated at these parameters (a non-finite Jacobian
                or the fitter's failure residual), with the fix.
        """
        pr = self.problem
        u_phys = jnp.asarray(pr.transform.to_unconstrained(dict(zip(self.names, self.values)), pr.base))
        u = jnp.concatenate([u_phys, jnp.asarray([_nuisance_of(d) for d in self.datas])])
        r, jac_u = pr.value_and_jac_u(u)
        if not (np.all(np.isfinite(jac_u)) and np.all(np.abs(np.asarray(r)) < 0.5 * pr.model.failed_residual)):
            raise FitSpecError(
                "a planned experiment could not be simulated at these parameters. "
                "Fix: check its drive and duration with sgcmg simulate"
            )

        def lnx(up):
            phys = pr.transform.to_physical(up, pr.base)
            return jnp.log(jnp.stack([phys[n] for n in self.names]))

        dlnx_du = np.asarray(jax.jacfwd(lnx)(u_phys))
        scale = pr.scales[self.channel]
        p = pr.n_phys
        jac_p = np.linalg.solve(dlnx_du.T, np.asarray(jac_u)[:, :p].T).T * scale
        return np.asarray(r) * scale, jac_p, np.asarray(jac_u)[:, p:] * scale

    def log_fisher_and_residual(self, inputs, ts, init, nuisance, sigma):
        """The information of one log about ln x with its nuisance eliminated (Schur complement),
        F = (J_p^T J_p - J_p^T J_n (J_n^T J_n)^-1 J_n^T J_p) / sigma^2, shape (p, p), and the
        residual (rad; its increments are the gimbal's motion per sample)."""
        jp, jn, r = self.jacobian(inputs, ts, init, nuisance)
        fpp, fpn, fnn = jp.T @ jp, jp.T @ jn, jn.T @ jn
        return (fpp - fpn @ jnp.linalg.solve(fnn, fpn.T)) / sigma**2, r

    def log_fisher(self, inputs, ts, init, nuisance, sigma) -> jax.Array:
        """``log_fisher_and_residual``'s information alone."""
        return self.log_fisher_and_residual(inputs, ts, init, nuisance, sigma)[0]


def _nuisance_of(data: LogData) -> float:
    return float(data.log["initial"]["spin_angle_rad"])


def _schur(f: np.ndarray, p: int) -> np.ndarray:
    """F_pp - F_pn F_nn^-1 F_np: the information about the first p variables with the rest fitted."""
    if f.shape[0] == p:
        return f
    fpp, fpn, fnn = f[:p, :p], f[:p, p:], f[p:, p:]
    return fpp - fpn @ np.linalg.solve(fnn, fpn.T)


def information_matrix(
    experiments: Sequence | Any,
    free: Sequence[str] | None = None,
    params=None,
    *,
    model: SGCMGFitModel | None = None,
    options: FitOptions | None = None,
) -> Information:
    """The Fisher information of planned experiments about ``free`` (default: the gimbal model's
    six: sigma0, sigma1, F_S, F_C, omega_s, preload) at ``params`` (an ``SGCMGParams``; default the
    paper's), from their descriptions (dicts or file paths; one or a list).

    The Jacobian is the fitter's own (``Problem._value_and_jac_u``, the one Levenberg-Marquardt
    uses: forward mode through diffrax, one log at a time), taken in the fit's unconstrained
    variables u and carried to ln x by the chain rule, J_lnx = J_u (d ln x / d u)^-1.  Each log's
    noise is ``measurement_sigma`` (angle noise and quantisation q^2/12); its flywheel phase
    (started at the description's ``initial.spin_angle_rad``) is a nuisance eliminated per log.

    Args:
        experiments: one experiment description or a list of them (dicts or JSON file paths,
            ``docs/experiments.md``).
        free: the free parameter names (default: the gimbal model's six).
        params: the ``SGCMGParams`` (SI) the information is taken at (default: the paper's set).
        model: the fit model, an ``SGCMGFitModel`` without the mount (default ``SGCMGFitModel()``).
        options: ``FitOptions`` of the fitter's ``Problem`` (default ``FitOptions()``).

    Returns:
        ``Information`` about the p free parameters: ``fisher`` (p, p) and ``fisher_logs``
        (n_logs, p, p) in relative units, with the absolute information, CRLB and correlations as
        its properties.

    Raises:
        ExperimentError: a bad description.
        FitSpecError: no experiments, a model other than the gimbal's without the mount, a planned
            mount, or an experiment that cannot be simulated at ``params``.
        sgcmg_jax.UnknownParameterError: a free name that names no parameter.
    """
    if isinstance(experiments, (str, dict)) or hasattr(experiments, "__fspath__"):
        experiments = [experiments]
    descs = [_as_desc(e) for e in experiments]
    if not descs:
        raise FitSpecError("no experiments given: pass at least one experiment description")
    im = InformationModel(descs, free, params, model=model, options=options)
    pr = im.problem
    p = pr.n_phys
    _r, jac_p, jac_n = im.planned_jacobian()  # rad per unit ln x, rad per rad of phase
    offs = np.cumsum([0] + pr.n_per_log)
    sig = np.array([measurement_sigma(d) for d in descs])
    fl = []
    for i in range(pr.n_logs):
        rows = slice(offs[i], offs[i + 1])
        ji = np.concatenate([jac_p[rows], jac_n[rows, i : i + 1]], axis=1)
        fl.append(_schur(ji.T @ ji / sig[i] ** 2, p))
    fisher_logs = np.stack(fl)
    return Information(
        names=list(im.names),
        values=im.values,
        fisher=fisher_logs.sum(axis=0),
        fisher_logs=fisher_logs,
        sigma=sig,
        labels=[d.label for d in im.datas],
    )


def crlb(
    experiments: Sequence | Any | Information,
    free: Sequence[str] | None = None,
    params=None,
    **kw,
) -> dict[str, dict[str, float]]:
    """Cramer-Rao bounds per parameter: {name: {value, crlb (SI), crlb_relative}} of an
    ``Information`` or of experiments (``information_matrix``'s arguments).

    Args:
        experiments: an ``Information``, or experiment descriptions as for ``information_matrix``.
        free: the free parameter names, for descriptions (default: the gimbal model's six).
        params: the ``SGCMGParams`` for descriptions (default: the paper's set).
        **kw: ``model`` and ``options``, passed on to ``information_matrix``.

    Returns:
        {name: {"value": x (SI), "crlb": smallest standard error of x (SI), "crlb_relative":
        smallest standard error of ln x (1, 0.05 = 5 %)}}.

    Raises:
        ExperimentError: a bad description.
        FitSpecError: as ``information_matrix``.
        sgcmg_jax.UnknownParameterError: a free name that names no parameter.
    """
    info = experiments if isinstance(experiments, Information) else information_matrix(experiments, free, params, **kw)
    return info.table()


def fit_crlb(problem: Problem, unc: Mapping[str, Any]) -> dict[str, float] | None:
    """The Cramer-Rao bound (SI) of a fit's free parameters for the logs it was given, at the
    fitted values, with each log's noise SD from the plug-in's ``measurement_noise`` (the gimbal:
    ``log_sigma``, the noise the experiment was planned with, not the fitted residuals):
    {name: crlb}.  ``unc``: ``_uncertainty.uncertainty``'s result.  With one noise level for all
    logs this is the fit's white-noise covariance with the residual variance replaced by the
    planned one (no new Jacobian); otherwise the fitter's physical Jacobian is recomputed and each
    log weighted by 1 / s_log^2.  Nuisances (phases) are fitted parameters here too.  None where
    the fit has more than one channel or the plug-in knows no noise level of a log."""
    if len(problem.channels) != 1:
        return None
    noise = [problem.model.measurement_noise(d) for d in problem.datas]
    if any(s is None for s in noise):
        return None
    scale = problem.scales[problem.channels[0][0]]
    sig = np.array(noise, dtype=np.float64) / scale  # residual units
    p = problem.n_phys
    if not np.all(sig > 0):
        return None
    if np.allclose(sig, sig[0], rtol=1e-12):
        var = np.diag(np.asarray(unc["cov"]))[:p] / float(unc["inflation"]) / float(unc["s2"]) * sig[0] ** 2
    else:
        x = np.asarray(unc["x"])
        _, jac = problem.value_and_jac_x(unc["u"])
        w = np.repeat(1.0 / sig, problem.n_per_log)
        colscale = np.where(np.abs(x) > 0, np.abs(x), 1.0)
        colscale[p:] = 1.0
        js = jac * colscale
        cov = np.linalg.pinv(js.T @ (js * w[:, None] ** 2), rcond=1e-14, hermitian=True)
        var = np.diag(cov)[:p] * colscale[:p] ** 2
    return {n: float(np.sqrt(max(v, 0.0))) for n, v in zip(problem.transform.names, var)}
