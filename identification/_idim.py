"""IDIM-LS: the EMPS benchmark's own estimator (inverse dynamic model, least squares), for axis logs.

The benchmark (Janot, Gautier and Brunot 2019, "Data set and reference models of EMPS"; its MATLAB
script of the IDIM-LS estimate, distributed with the data) identifies the axis from the inverse model

    F(t) = M q''(t) + F_v q'(t) + F_C sign(q'(t)) + F_0              (N; N m on a rotary axis)

linear in the parameters, with F = gtau * vir the logged force (the loop's gain x command; the
logged input of an open-loop log) and the derivatives of the measured position q taken as:

1. q_f = filtfilt(butter(4, f_c / f_nyq), q): a zero-phase 4th-order Butterworth low-pass, the
   cut-off f_c = 100 Hz (five times the 20 Hz bandwidth of the dynamics it assumes);
2. q'_f, q''_f: central differences of q_f (then of q'_f);
3. the first 50 samples dropped (the filter's and the differences' edge);
4. "parallel decimation": every column of the observation matrix X = [q''_f, q'_f, sign q'_f, 1]
   and the force vector are decimated alike by MATLAB's ``decimate`` (a zero-phase Chebyshev I
   low-pass, order 8, 0.05 dB ripple, cut-off 0.8 f_nyq / n_d, then every n_d-th sample, aligned
   on the last sample), n_d = round(0.8 f_nyq / (2 x 20 Hz)) = 10 at 1 kHz: the force's content
   above the model's band (noise, the loop's reaction to the encoder steps, resonances) is
   removed from both sides of the equation;
5. theta = argmin ||y - X theta||^2 (QR), with the standard errors the benchmark prints:
   sigma_i = std(y - X theta) sqrt([(X^T X)^-1]_ii), and the relative error
   ||y - X theta|| / ||y|| (%).

``idim_ls`` follows these steps exactly (``matlab_filtfilt`` and ``matlab_decimate`` reproduce
MATLAB's edge handling), so that on ``DATA_EMPS`` it gives the published values to the digits
printed (M 95.1089 kg, F_v 203.5034 N s/m, F_C 20.3935 N, F_0 -3.1648 N; tests/test_idim.py).
Every setting is an argument, for the sensitivity studies of docs/real_data.md.

It is a linear estimator of the inverse model, biased where the regressors carry noise
(errors in variables: a filter too wide passes the encoder's quantisation noise, amplified
(2 pi f)^2 in q'', into X) and blind to anything the inverse model leaves out; the axis
plug-in's output-error fit (``AxisFitModel``) starts from it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from typing import cast

import numpy as np
from scipy import signal, stats

import sgcmg_jax as sj

from ._errors import FitSpecError
from .logs._axislog import AxisLog

# the benchmark's choices, from the dynamics' bandwidth it assumes (20 Hz)
# the 95 % normal quantile of the Wald intervals (the fitter's _intervals has the same; an estimator
# on the logs does not import the fitter)
_T95 = float(stats.norm.ppf(0.975))
BANDWIDTH_HZ = 20.0
CUTOFF_HZ = 5 * BANDWIDTH_HZ
ORDER = 4
BORDER = 50
COLUMNS = {"inertia": "q''", "viscous": "q'", "F_C": "sign(q')", "offset": "1"}
FRICTION_COLUMNS = {"none": ("inertia", "offset"), "coulomb": ("inertia", "viscous", "F_C", "offset")}


def _ba(design) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of a scipy filter design returned in its default "ba" form."""
    b, a = cast(tuple, design)[:2]
    return np.asarray(b), np.asarray(a)


def matlab_filtfilt(b, a, x) -> np.ndarray:
    """MATLAB's ``filtfilt``: odd reflection of 3 (n - 1) samples at each end, the steady-state
    initial conditions of ``lfilter_zi``, forward then backward (zero phase)."""
    n = max(len(a), len(b))
    return signal.filtfilt(b, a, x, padtype="odd", padlen=3 * (n - 1))


def matlab_decimate(x, r: int) -> np.ndarray:
    """MATLAB's ``decimate(x, r)`` (its default IIR form): Chebyshev I low-pass of order 8, 0.05 dB
    ripple, cut-off 0.8 / r of Nyquist, applied by ``filtfilt``, then every r-th sample so that the
    last sample is kept (``x(nbeg:r:end)``, nbeg = r - (r ceil(n / r) - n)).  ``r`` = 1: ``x``."""
    x = np.asarray(x, np.float64)
    if r == 1:
        return x.copy()
    b, a = _ba(signal.cheby1(8, 0.05, 0.8 / r))
    y = matlab_filtfilt(b, a, x)
    n = x.size
    nbeg = r - (r * math.ceil(n / r) - n)
    return y[nbeg - 1 :: r]


def nominal_rate(period_s: float) -> float:
    """The sample rate (Hz) to 4 significant digits where the period is within 1e-4 of it.  EMPS
    stores its time stamps in single precision: their median step reads 1.00002 ms, which would
    move M by 4e-5 relative (95.1059 instead of the benchmark's 95.1089 kg, whose script uses
    exactly 1 kHz)."""
    fs = 1.0 / period_s
    rounded = float(f"{fs:.4g}")
    return rounded if abs(fs / rounded - 1) < 1e-4 else fs


@dataclasses.dataclass(frozen=True)
class IdimSettings:
    """The estimator's settings; the defaults are the benchmark's.

    Args:
        cutoff_hz: Butterworth cut-off on the position (Hz; default 100).
        order: its order (default 4).
        decimation: n_d (None, default: round(0.8 f_nyq / (2 x 20 Hz)), 10 at 1 kHz; 1: no decimation).
        border: samples dropped at the start (default 50).
        end_border: samples dropped at the end: 0 (default, the benchmark's), or None: none where
            the record ends at rest, else ``END_SETTLING`` fs / f_c (50 at 100 Hz and 1 kHz).  A
            record that ends moving needs them: the zero-phase filter's start-up at the far end
            assumes a signal at rest there, and on a position still ramping it leaves a spurious
            acceleration transient (HSM150 at 180-300 rad/s: 730-1230 rad/s^2, which pulled the inertia
            from 9.1e-5 to 4.4e-5 kg m^2; docs/real_data.md, "HSM150's inertia"; on EMPS, which ends
            at 0.042 m/s, it moves M by 0.007 kg).  "At rest": the speed over the last
            ``END_SETTLING`` fs / f_c samples below 1 % of the record's fastest (99th percentile).
        delay_samples: the force is paired with the position ``delay_samples`` later (a transport delay
            between command and motion; 0 in the benchmark, the default; for sensitivity studies).
        notch_hz: band-stop (Hz, low, high) applied to position and force alike before everything else
            (None in the benchmark, the default; for the 440 Hz bump study).
    """

    cutoff_hz: float = CUTOFF_HZ
    order: int = ORDER
    decimation: int | None = None
    border: int = BORDER
    end_border: int | None = 0
    delay_samples: int = 0
    notch_hz: tuple[float, float] | None = None

    def resolved_decimation(self, fs: float) -> int:
        if self.decimation is not None:
            return int(self.decimation)
        return max(1, round(0.8 * (fs / 2) / (2 * BANDWIDTH_HZ)))


@dataclasses.dataclass
class IdimResult:
    """IDIM-LS estimates (made by ``idim_ls``).

    Units those of the logs' axis: linear | rotary.  p parameters, N decimated rows.

    Attributes:
        names: parameter names of ``sgcmg_jax.AxisParams`` (inertia = M or J, viscous = F_v, F_C,
            offset = F_0), length p.
        values: the estimates, shape (p,) (kg | kg m^2, N s/m | N m s/rad, N | N m).
        stderr: the benchmark's standard errors, shape (p,), same units.
        relative_error: ||e|| / ||y|| (fraction, not %) over the decimated rows.
        residual_std: std(e) (N | N m).
        condition: cond(X).
        n_rows: decimated rows N.
        settings: the ``IdimSettings`` used.
        fs: sample rate (Hz).
        per_log: rows per log label.
        X: the observation matrix, shape (N, p).
        y: the force rows (N | N m), shape (N,).
        inertia_half_cutoff: the inertia estimated with the cut-off halved (None where not checked).
        warnings: what the checks found, one sentence each: where the inertia moves by more than
            ``CUTOFF_CHECK_TOLERANCE`` when the cut-off is halved, it is set by the band between the
            two cut-offs (noise, a ripple, an unmodelled mode), not by the low-frequency dynamics.
    """

    names: list[str]
    values: np.ndarray
    stderr: np.ndarray
    relative_error: float
    residual_std: float
    condition: float
    n_rows: int
    settings: IdimSettings
    fs: float
    per_log: dict[str, int]
    X: np.ndarray = dataclasses.field(repr=False)
    y: np.ndarray = dataclasses.field(repr=False)
    inertia_half_cutoff: float | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, (float(v) for v in self.values)))

    def table(self) -> str:
        lines = [f"{'parameter':<12}{'value':>14}{'std. error':>13}{'rel. std %':>12}"]
        for n, v, s in zip(self.names, self.values, self.stderr):
            lines.append(f"{n:<12}{v:>14.6g}{s:>13.3g}{100 * s / abs(v) if v else np.inf:>12.3g}")
        s = self.settings
        lines.append(
            f"IDIM-LS: Butterworth order {s.order} at {s.cutoff_hz:g} Hz (filtfilt), central differences, "
            f"decimation {s.resolved_decimation(self.fs)}, {self.n_rows} rows, cond(X) {self.condition:.3g}, "
            f"relative error {100 * self.relative_error:.3g} %"
        )
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def idim_force(log: AxisLog) -> np.ndarray:
    """The force of the inverse model (N | N m): the logged input, or the loop's gain x command."""
    if log.loop is None:
        return np.asarray(log.force, np.float64)
    return float(log.loop["gain"]) * np.asarray(log.command, np.float64)


# samples (x fs / f_c) of the filter's start-up transient dropped at the end of a record that ends moving
END_SETTLING = 5.0


def _end_border(q: np.ndarray, h: float, s: IdimSettings) -> int:
    """``IdimSettings.end_border`` resolved for the position record ``q`` (period ``h``)."""
    if s.end_border is not None:
        return int(s.end_border)
    m = int(math.ceil(END_SETTLING / (h * s.cutoff_hz)))
    if q.size < 4 * m:
        return 0
    speed = np.abs(np.diff(q)) / h
    fastest = float(np.percentile(speed, 99))
    v_end = abs(float(q[-1] - q[-1 - m])) / (m * h)
    return m if fastest > 0 and v_end > 0.01 * fastest else 0


def idim_rows(
    log: AxisLog, settings: IdimSettings = IdimSettings(), friction: str = "coulomb"
) -> tuple[np.ndarray, np.ndarray, float]:
    """The decimated observation matrix X (rows x parameters) and force y of one log, and its
    sample rate (Hz): steps 1-4 of the module docstring."""
    if not isinstance(log, AxisLog):
        raise FitSpecError(
            f"{getattr(log, 'path', log)}: IDIM-LS (--method idim) is the EMPS benchmark's estimator for "
            "axis (axis-log/1) logs; this is a gimbal log. Fix: fit gimbal logs with --method lm (the default)"
        )
    if friction not in FRICTION_COLUMNS:
        raise FitSpecError(
            f"IDIM-LS has the benchmark's regressors (mass, viscous, Coulomb, offset): friction={friction!r} "
            f"is not linear in its parameters. Fix: use --friction coulomb or none with --method idim"
        )
    fs = nominal_rate(float(log.sample_period_s))
    h = 1.0 / fs
    s = settings
    if not (0 < s.cutoff_hz < fs / 2):
        raise FitSpecError(
            f"IDIM-LS cut-off {s.cutoff_hz} Hz: it must lie between 0 and the Nyquist frequency {fs / 2:g} Hz. "
            f"Fix: choose a cut-off below {fs / 2:g} Hz (the benchmark's is 100 Hz at 1 kHz)"
        )
    nd = s.resolved_decimation(fs)
    q = np.asarray(log.position, np.float64)
    f = idim_force(log)
    if s.notch_hz is not None:
        bs, as_ = _ba(signal.butter(2, [s.notch_hz[0] / (fs / 2), s.notch_hz[1] / (fs / 2)], btype="bandstop"))
        q, f = matlab_filtfilt(bs, as_, q), matlab_filtfilt(bs, as_, f)
    k = int(s.delay_samples)
    if k > 0:  # the force at t explains the motion at t + k h
        q, f = q[k:], f[:-k]
    elif k < 0:
        q, f = q[:k], f[-k:]
    eb = _end_border(q, h, s)
    need = s.border + eb + 3 * max(s.order, 8) + 4 * nd + 4
    if q.size < need:
        raise FitSpecError(
            f"{log.path}: {q.size} samples are too few for IDIM-LS (at least {need} with border {s.border}, "
            f"decimation {nd}). Fix: use a longer log, or smaller border/decimation"
        )
    b, a = _ba(signal.butter(s.order, s.cutoff_hz / (fs / 2)))
    qf = matlab_filtfilt(b, a, q)
    # np.gradient: central differences inside, one-sided at the two ends (which ``BORDER`` drops at the start)
    v = np.gradient(qf, h)
    acc = np.gradient(v, h)
    sl = slice(s.border - 1, q.size - eb)  # MATLAB's n_border:N_pts where eb = 0
    cols = {"inertia": acc[sl], "viscous": v[sl], "F_C": np.sign(v[sl]), "offset": np.ones(v[sl].size)}
    X = np.column_stack([matlab_decimate(cols[n], nd) for n in FRICTION_COLUMNS[friction]])
    y = matlab_decimate(f[sl], nd)
    return X, y, fs


# the inertia may move by this fraction when the cut-off is halved (EMPS: 0.2 % from 100 to 50 Hz)
CUTOFF_CHECK_TOLERANCE = 0.2


def idim_ls(
    logs: Sequence[AxisLog] | AxisLog,
    settings: IdimSettings = IdimSettings(),
    *,
    friction: str = "coulomb",
    rank_tolerant: bool = False,
    check_cutoff: bool = True,
) -> IdimResult:
    """IDIM-LS (the inverse-model least squares of the EMPS benchmark) on one or several axis logs.

    Rows are stacked; each log is filtered and decimated on its own.

    Args:
        logs: one ``AxisLog`` or a sequence of them.
        settings: the estimator's ``IdimSettings`` (default: the benchmark's).
        friction: "coulomb" (default: the benchmark's four regressors) or "none" (mass and offset).
        rank_tolerant: on a rank-deficient observation matrix return the minimum-norm solution with
            standard errors inf (a fit's start only) instead of raising (default False).
        check_cutoff: estimate again with the cut-off halved, and (with ``end_border`` 0, where a
            record ends moving) without its end transient, and warn (``IdimResult.warnings``) where
            the inertia moves by more than ``CUTOFF_CHECK_TOLERANCE`` (default True): the inverse
            model's inertia should come from the dynamics' band, well below the cut-off.

    Returns:
        The ``IdimResult``.

    Raises:
        FitSpecError: no logs, gimbal logs, a friction law that is not linear in its parameters, logs
            too short, a cut-off at or above Nyquist, or a rank-deficient observation matrix (unless
            ``rank_tolerant``).
    """
    logs = [logs] if isinstance(logs, AxisLog) else list(logs)
    if not logs:
        raise FitSpecError("IDIM-LS needs at least one axis log. Fix: pass the logs to fit")
    Xs, ys, per_log, rates = [], [], {}, []
    for lg in logs:
        X, y, fs = idim_rows(lg, settings, friction)
        Xs.append(X)
        ys.append(y)
        per_log[getattr(lg, "label", str(lg))] = int(y.size)
        rates.append(fs)
    if max(rates) > 1.01 * min(rates):
        raise FitSpecError(
            f"IDIM-LS logs sampled at different rates ({min(rates):g} to {max(rates):g} Hz). Fix: fit them separately"
        )
    X, y = np.concatenate(Xs), np.concatenate(ys)
    names = list(FRICTION_COLUMNS[friction])
    rank = np.linalg.matrix_rank(X)
    if rank < X.shape[1] and not rank_tolerant:
        raise FitSpecError(
            f"IDIM-LS observation matrix has rank {rank} < {X.shape[1]}: the logs do not excite every "
            f"regressor of {names} (e.g. motion in one direction only leaves Coulomb friction and the "
            "offset inseparable). Fix: add logs with motion in both directions, or use --friction none"
        )
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ theta
    sd = float(np.std(e, ddof=1))
    if rank < X.shape[1]:
        stderr = np.full(X.shape[1], np.inf)
    else:
        stderr = sd * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
    half, warnings = None, []
    if check_cutoff and "inertia" in names and rank == X.shape[1]:
        try:
            r2 = idim_ls(
                logs,
                dataclasses.replace(settings, cutoff_hz=settings.cutoff_hz / 2),
                friction=friction,
                rank_tolerant=True,
                check_cutoff=False,
            )
            half = float(r2.values[names.index("inertia")])
        except FitSpecError:  # too short for the slower filter: not checked
            half = None
        m = float(theta[names.index("inertia")])
        if settings.end_border == 0:
            auto = dataclasses.replace(settings, end_border=None)
            ends = [lg.label for lg in logs if _end_border(np.asarray(lg.position), float(lg.sample_period_s), auto)]
            if ends:
                r3 = idim_ls(logs, auto, friction=friction, rank_tolerant=True, check_cutoff=False)
                m3 = float(r3.values[names.index("inertia")])
                if abs(m3 - m) > CUTOFF_CHECK_TOLERANCE * abs(m):
                    warnings.append(
                        f"{', '.join(ends)} end(s) moving: the filter's end transient puts a spurious "
                        f"acceleration there, and the inertia is {m:.4g} with it but {m3:.4g} without "
                        "(IdimSettings(end_border=None) drops it)"
                    )
        if half is not None and abs(half - m) > CUTOFF_CHECK_TOLERANCE * abs(m):
            warnings.append(
                f"the inertia is {m:.4g} at the {settings.cutoff_hz:g} Hz cut-off but {half:.4g} at "
                f"{settings.cutoff_hz / 2:g} Hz: it is set by the band between them, not by the "
                "low-frequency dynamics (noise, a ripple, a mode the model lacks, or a filter's end "
                "transient); do not trust it, and prefer output error (sgcmg fit --method lm)"
            )
    return IdimResult(
        names=names,
        values=theta,
        stderr=stderr,
        relative_error=float(np.linalg.norm(e) / np.linalg.norm(y)),
        residual_std=sd,
        condition=float(np.linalg.cond(X)),
        n_rows=int(y.size),
        settings=settings,
        fs=float(np.mean(rates)),
        per_log=per_log,
        X=X,
        y=y,
        inertia_half_cutoff=half,
        warnings=warnings,
    )


UNITS = {
    "linear": {"inertia": "kg", "viscous": "N s/m", "F_C": "N", "offset": "N"},
    "rotary": {"inertia": "kg m^2", "viscous": "N m s/rad", "F_C": "N m", "offset": "N m"},
}


def idim_document(res: IdimResult, logs: Sequence[AxisLog], *, command: str | None = None) -> dict:
    """fit.json for an IDIM-LS estimate, in the shape of ``identification.result_document``.

    Args:
        res: the ``IdimResult``.
        logs: the axis logs it was estimated from (their paths and hashes are recorded).
        command: the command line that made it (default None).

    Returns:
        A JSON-ready dict (format "sgcmg-fit/1": parameters with value, stderr, ci95 = value +- 1.96
        stderr, unit; correlation; model; cost; status; method "idim"; data; software; command) plus
        ``idim``: the settings, the relative error, cond(X) and the rows; units those of the logs'
        axis (linear or rotary).
    """
    cov = np.linalg.pinv(res.X.T @ res.X) * res.residual_std**2
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    params = {
        n: dict(
            value=float(v),
            stderr=float(s),
            ci95=[float(v - _T95 * s), float(v + _T95 * s)],
            interval="Wald (IDIM-LS, white-residual least squares)",
            unit=UNITS[logs[0].axis][n],
            start=None,
        )
        for n, v, s in zip(res.names, res.values, res.stderr)
    }
    e = res.y - res.X @ res.values
    s = res.settings
    return dict(
        format="sgcmg-fit/1",
        parameters=params,
        correlation=dict(names=list(res.names), matrix=corr.tolist()),
        model="axis",
        cost=float(0.5 * e @ e),
        iterations=1,
        evaluations=0,
        status="linear least squares (IDIM-LS)",
        status_detail=(
            "the EMPS benchmark's inverse-model estimator: no simulation, no iterations; standard errors "
            "assume white residuals"
        ),
        method="idim",
        idim=dict(
            cutoff_hz=s.cutoff_hz,
            order=s.order,
            decimation=s.resolved_decimation(res.fs),
            border=s.border,
            end_border=s.end_border,
            end_border_used={
                lg.label: _end_border(np.asarray(lg.position), float(lg.sample_period_s), s) for lg in logs
            },
            delay_samples=s.delay_samples,
            notch_hz=list(s.notch_hz) if s.notch_hz else None,
            sample_rate_hz=res.fs,
            relative_error=res.relative_error,
            residual_std=res.residual_std,
            condition=res.condition,
            rows=res.n_rows,
            rows_per_log=res.per_log,
            inertia_half_cutoff=res.inertia_half_cutoff,
            warnings=list(res.warnings),
        ),
        data=[dict(path=str(lg.path), sha256=lg.sha256, sidecar_sha256=lg.sidecar_sha256) for lg in logs],
        software=dict(sgcmg_jax=sj.__version__, numpy=np.__version__, python=sys.version.split()[0]),
        command=command,
    )


def write_idim_result(res: IdimResult, logs: Sequence[AxisLog], path, *, command=None, extra=None) -> dict:
    """Write ``idim_document`` atomically to ``path`` (``sgcmg_jax.atomic_write_json``).

    Args:
        res: the ``IdimResult``.
        logs: the axis logs it was estimated from.
        path: the file to write.
        command: the command line that made it (default None).
        extra: further top-level entries (None values are dropped).

    Returns:
        The document written.
    """
    doc = idim_document(res, logs, command=command)
    doc.update({k: v for k, v in (extra or {}).items() if v is not None})
    sj.atomic_write_json(path, doc)
    return doc
