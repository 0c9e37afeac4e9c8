"""EMPS output error with the bench's sampled controller (issue 30): the tables of docs/real_data.md.

The output-error fit of DATA_EMPS (Coulomb + viscous, 4 free parameters, started from IDIM-LS,
30 iterations at most) with the loop simulated continuously (``loop="continuous"``, the fit of
issue 14) and as the bench's digital controller (``loop="sampled"``) with each velocity estimate
and computation delay; each validated on DATA_EMPS_PULSES.  Then what stands between output error
and the published IDIM-LS values: the sgn smoothing width, and a synthetic twin of the bench (the
published values as truth, the two-sample velocity, a 5e-8 m encoder: ``idim_emps.sampled_twin``)
on which both estimators are run; and the same twin with our sampled output-error values as
its truth, on which IDIM-LS is run (does it read the published values?).

    nice -n 10 python benchmarks/sampled_emps.py        # resumes: finished cases are kept

Writes benchmarks/results/sampled_emps.json atomically after every case.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))

from idim_emps import PUBLISHED, REAL, emps_logs, sampled_twin  # noqa: E402

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

OUT = HERE / "results" / "sampled_emps.json"
FREE = ["inertia", "viscous", "F_C", "offset"]
CASES = {
    "continuous": dict(loop="continuous"),
    "sampled_true": dict(loop="sampled", velocity="true"),
    "sampled_backward": dict(loop="sampled", velocity="backward"),
    "sampled_central2": dict(loop="sampled", velocity="central2"),
    "sampled_central2_delay1": dict(loop="sampled", velocity="central2", delay_samples=1),
    "sampled_backward_delay1": dict(loop="sampled", velocity="backward", delay_samples=1),
}


def _save(rec):
    sj.atomic_write_text(OUT, json.dumps(rec, indent=2, default=float) + "\n")


def case(rec, name, fn):
    if name in rec:
        print(f"[{name}] kept from the record")
        return rec[name]
    t0, load0 = time.time(), os.getloadavg()[0]
    out = dict(fn(), wall_s=round(time.time() - t0, 1), load=[round(load0, 2), round(os.getloadavg()[0], 2)])
    rec[name] = out
    _save(rec)
    print(f"[{name}] {out['wall_s']} s: " + json.dumps(out, default=float)[:300], flush=True)
    return out


def oe(est, val, base_extra=None, **kw):
    model = idn.AxisFitModel("coulomb", closed_loop=True, **kw)
    base = model.start_params([est], idn.FitOptions())
    if base_extra:
        base = model.set_params(base, base_extra)
    res = idn.fit([est], FREE, base=base, model=model, options=idn.FitOptions(max_iterations=30, progress=False))
    vals = dict(zip(res.names, map(float, res.values)))
    out = dict(
        values=vals,
        ci95={n: [float(x) for x in res.ci95[i]] for i, n in enumerate(res.names)},
        relative_to_published={n: vals[n] / PUBLISHED[n] - 1 for n in FREE},
        iterations=int(res.iterations),
        converged=bool(res.converged),
        cost=float(res.cost),
        eps_v=float(base.eps_v),
        fit_wall_s=float(res.wall_time_s),
    )
    if val is not None:
        v = idn.validate_axis(model, model.set_params(base, vals), val)
        out["validation"] = {k: float(v[k]) for k in ("position_rms", "position_rel", "velocity_rel", "force_rel")}
    return out


def main():
    from _common import machine_info

    rec = json.loads(OUT.read_text()) if OUT.exists() else {}
    rec.setdefault("machine", machine_info())
    rec["command"] = "nice -n 10 python benchmarks/sampled_emps.py"
    rec["data"] = str(REAL / "emps")
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        est, val = emps_logs(tmp)
        for name, kw in CASES.items():
            case(rec, name, lambda kw=kw: oe(est, val, **kw))
        # the sgn smoothing width: 1e-3 of the fastest speed by default (1.3e-4 m/s); ten times narrower
        case(rec, "sampled_central2_eps_1e-5", lambda: oe(est, val, {"eps_v": 1e-5}, loop="sampled"))

        def twin():
            lg = sampled_twin(est, tmp, "twin", velocity="two_sample", hold=True)
            r = idn.idim_ls(lg)
            return dict(
                truth=PUBLISHED,
                idim=r.as_dict(),
                idim_relative_to_truth={n: r.as_dict()[n] / PUBLISHED[n] - 1 for n in FREE},
                oe_sampled_central2=oe(lg, None, loop="sampled", velocity="central2"),
                oe_continuous=oe(lg, None, loop="continuous"),
            )

        case(rec, "twin_central2", twin)

        def closure():
            """The twin with our output-error values (sampled_central2) as its truth: does IDIM-LS on
            it read the published values, i.e. is the remaining gap IDIM-LS's own bias on a sampled
            loop?"""
            truth = rec["sampled_central2"]["values"]
            lg = sampled_twin(est, tmp, "closure", velocity="two_sample", hold=True, params=truth)
            r = idn.idim_ls(lg).as_dict()
            return dict(
                truth=truth,
                idim=r,
                idim_relative_to_published={n: r[n] / PUBLISHED[n] - 1 for n in FREE},
                idim_relative_to_truth={n: r[n] / truth[n] - 1 for n in FREE},
            )

        case(rec, "twin_of_our_estimate", closure)
    _save(rec)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
