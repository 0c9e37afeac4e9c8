"""HSM150's inertia (issue 30): why IDIM-LS gave J = 4.39e-5 kg m^2 against output error's 1.57e-4.

Each hypothesis measured on the twelve records: the data's units (the logged velocity against the
position's derivative, the encoder quantum), the torque (measured against commanded, the current's
torque constant, the step as measured), the time constants of the spin-up and the step (J = B tau,
B from the steady speeds), IDIM-LS's cut-off, delay and a 60-68 Hz band-stop (the 64 Hz comb), the
friction per record, and the filter's end transient (``IdimSettings.end_border``)
then IDIM-LS
validated on the held-out repeats with and without it.

    nice -n 10 python benchmarks/hsm150_inertia.py     # about a minute

Writes benchmarks/results/hsm150_inertia.json.
"""

import glob
import json
import pathlib
import sys
import tempfile

import numpy as np
from scipy.optimize import curve_fit

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import identification as idn  # noqa: E402
from identification import IdimSettings, idim_ls  # noqa: E402

REAL = HERE.parent.parent / "shared" / "real-data" / "hsm150"
if not REAL.is_dir():
    REAL = pathlib.Path("/work/shared/real-data/hsm150")
OUT = HERE / "results" / "hsm150_inertia.json"


def main():
    tmp = pathlib.Path(tempfile.mkdtemp())
    logs = {}
    for f in sorted(glob.glob(str(REAL / "idf_*.mat"))):
        stem = pathlib.Path(f).stem
        logs[stem] = idn.hsm150_to_log(f, tmp / stem)
    est = [lg for k, lg in logs.items() if k.endswith("_1")]
    out = {"command": "nice -n 10 python benchmarks/hsm150_inertia.py"}
    # (a) units: the logged velocity against the position's derivative; the position's quantum
    u = {}
    for k, lg in logs.items():
        t, q, v = np.asarray(lg.t), np.asarray(lg.position), np.asarray(lg.velocity)
        dq = np.gradient(q, t)
        slope = float(np.dot(dq, v) / np.dot(v, v))
        steps = np.abs(np.diff(q))
        steps = steps[steps > 0]
        # lag of the logged velocity behind the derivative (cross-correlation, samples)
        lags = range(-20, 21)
        c = [np.dot(dq[30:-30], np.roll(v, -L)[30:-30]) for L in lags]
        u[k] = dict(
            dq_over_v=slope,
            quantum_rad=float(steps.min()),
            quantum_over_2pi_1e4=float(steps.min() / (2 * np.pi / 1e4)),
            velocity_lead_samples=int(list(lags)[int(np.argmax(c))]),
            dt=float(np.median(np.diff(t))),
        )
    out["units"] = u
    # (b) torque: measured vs commanded (gain, lag), current vs measured (the torque constant)
    tq = {}
    for k, lg in logs.items():
        tin = np.asarray(lg.force)
        tm = np.asarray(lg.extras["x_measured_torque_Nm"])
        cur = np.asarray(lg.extras["x_current_A"])
        g = float(np.dot(tm, tin) / np.dot(tin, tin))
        kt = float(np.dot(tm, cur) / np.dot(cur, cur))
        # step response of the measured torque at the 10 s step: samples to 63 %
        t = np.asarray(lg.t)
        i0 = int(np.argmin(np.abs(t - 10.0)))
        w = np.convolve(tm, np.ones(5) / 5, "same")
        before, after = np.median(tm[i0 - 500 : i0 - 10]), np.median(tm[i0 + 500 : i0 + 2000])
        frac = (w[i0 - 20 : i0 + 200] - before) / (after - before)
        k63 = int(np.argmax(frac > 0.63)) - 20
        tq[k] = dict(
            measured_over_input=g,
            measured_over_current=kt,
            rms_diff=float(np.sqrt(np.mean((tm - tin) ** 2))),
            mean_diff=float(np.mean(tm - tin)),
            step_63pct_samples=k63,
            step_input=float(np.median(tin[i0 + 500 : i0 + 2000]) - np.median(tin[i0 - 500 : i0 - 10])),
            step_measured=float(after - before),
        )
    out["torque"] = tq
    # (c) the spin-up and step time constants from the velocity: v = v_inf + (v0 - v_inf) exp(-(t - t0) / tau)
    tc = {}
    for k, lg in logs.items():
        t, v = np.asarray(lg.t), np.asarray(lg.velocity)
        r = {}
        for name, (a, b) in {"spin_up": (0.0, 10.0), "step": (10.0, 20.0)}.items():
            m = (t >= a + 0.005) & (t < b - 0.005)
            tt, vv = t[m] - a, v[m]
            f = lambda x, vinf, v0, tau: vinf + (v0 - vinf) * np.exp(-x / tau)
            p, _ = curve_fit(f, tt, vv, p0=[vv[-500:].mean(), vv[0], 1.0])
            r[name] = dict(
                v_inf=float(p[0]), tau_s=float(p[2]), rms_rad_s=float(np.sqrt(np.mean((f(tt, *p) - vv) ** 2)))
            )
        tc[k] = r
    out["time_constants"] = tc
    # B from the steady speeds at the two torques of each record, J = B tau
    jt = {}
    for k in logs:
        lg = logs[k]
        t, tin = np.asarray(lg.t), np.asarray(lg.force)
        T1, T2 = np.median(tin[(t > 8) & (t < 10)]), np.median(tin[(t > 18) & (t < 20)])
        v1, v2 = tc[k]["spin_up"]["v_inf"], tc[k]["step"]["v_inf"]
        B = (T2 - T1) / (v2 - v1)
        jt[k] = dict(B_from_steady=float(B), J_step=float(B * tc[k]["step"]["tau_s"]))
    out["J_from_time_constant"] = jt
    # (d) IDIM-LS on the four estimation records: cut-off, delay, the 64 Hz comb, the rows it weights
    M = lambda s: dict(zip(("J", "B", "F_C", "offset"), map(float, idim_ls(est, s, rank_tolerant=True).values)))
    out["idim_cutoff"] = {str(c): M(IdimSettings(cutoff_hz=c)) for c in (5.0, 10.0, 20.0, 50.0, 100.0, 200.0)}
    out["idim_delay"] = {str(d): M(IdimSettings(delay_samples=d)) for d in (-20, -5, 0, 5, 20, 50)}
    out["idim_notch_60_68"] = M(IdimSettings(notch_hz=(60.0, 68.0)))
    out["idim_end_border"] = {
        f"{int(c)}hz_end{eb}": M(IdimSettings(cutoff_hz=c, end_border=eb))
        for c in (10.0, 50.0, 100.0, 200.0)
        for eb in (0, 20, 50, 100, 200, 500)
    }

    for sel in ("repeat1", "all12"):
        L = [logs[n] for n in sorted(logs) if sel == "all12" or n.endswith("_1")]
        for c in (5.0, 10.0, 20.0, 50.0, 100.0):
            r = idim_ls(L, IdimSettings(cutoff_hz=c), rank_tolerant=True, check_cutoff=False)
            X, y = r.X, r.y
            # per-record friction: J shared, [v, 1] per record
            cols = [X[:, 0]]
            i0 = 0
            for lg in L:
                n = r.per_log[lg.label]
                for j in (1, 3):
                    col = np.zeros(y.size)
                    col[i0 : i0 + n] = X[i0 : i0 + n, j]
                    cols.append(col)
                i0 += n
            A = np.column_stack(cols)
            th = np.linalg.lstsq(A, y, rcond=None)[0]
            e = y - A @ th
            out[f"per_record_friction_{sel}_cut{int(c)}"] = dict(
                J_shared_friction=float(r.values[0]),
                J_per_record_friction=float(th[0]),
                rel_err_shared=r.relative_error,
                rel_err_per_record=float(np.linalg.norm(e) / np.linalg.norm(y)),
            )

    val = [lg for k, lg in logs.items() if not k.endswith("_1")]
    model = idn.AxisFitModel("coulomb", closed_loop=False)
    base = model.start_params(est, idn.FitOptions())
    for name, s in (
        ("benchmark", IdimSettings()),
        ("end_border", IdimSettings(end_border=None)),
        ("end_border_10hz", IdimSettings(end_border=None, cutoff_hz=10.0)),
    ):
        r = idim_ls(est, s, rank_tolerant=True)
        p = model.set_params(base, r.as_dict())
        vr = {lg.label: float(idn.validate_axis(model, p, lg)["velocity_rel"]) for lg in val}
        out[f"validation_{name}"] = dict(
            values=r.as_dict(),
            stderr=dict(zip(r.names, map(float, r.stderr))),
            rel=r.relative_error,
            cond=r.condition,
            validation=vr,
            mean=float(np.mean(list(vr.values()))),
        )

    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
