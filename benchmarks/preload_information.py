"""How fast the preload's information changes near the truth on the designed experiment set
(why its Wald intervals undercover in the Monte Carlo of ``experiment_design_mc.py``).

    python benchmarks/preload_information.py [--devices 2]

The CRLB of the six parameters of ``experiment_design_mc.py`` on the designed set (ripple-free
descriptions, ``identification.information_matrix``) at the truth ``data/params_true.json``, at
the truth with the preload 0.5 % lower and higher (about one bound), and at the values where the
ripple-free Monte Carlo's designed seeds 0 and 1 ended (``experiment_design_mc_ripple0.json``).
Writes ``benchmarks/results/preload_information.json`` atomically.
"""

from __future__ import annotations

import json
import sys

import experiment_design_mc as m  # noqa: E402  (sets --devices before jax starts)

import identification as idf  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

OUT = m.HERE / "results" / "preload_information.json"


def main() -> None:
    truth = sj.load_params(m.REPO / "data" / "params_true.json")
    descs = m.designed(str(m.HERE / "results" / "experiment_design"), 0.0)
    rec = json.loads((m.HERE / "results" / "experiment_design_mc_ripple0.json").read_text())
    points = {"truth": truth}
    p0 = float(sj.get_param(truth, "bearing.preload"))
    for f in (0.995, 1.005):
        points[f"preload x{f}"] = sj.set_params(truth, {"bearing.preload": p0 * f})
    for seed in ("0", "1"):
        points[f"fit of seed {seed} (no ripple)"] = sj.set_params(
            truth, rec["sets"]["designed"]["fits"][seed]["values"]
        )
    out = {}
    for k, p in points.items():
        info = idf.information_matrix(descs, m.FREE, p)
        out[k] = dict(crlb_relative=dict(zip(m.FREE, info.crlb_relative.tolist())))
        print(k, " ".join(f"{n.split('.')[1]} {100 * c:.3g}%" for n, c in zip(m.FREE, info.crlb_relative)), flush=True)
    sj.atomic_write_json(
        OUT, dict(command="python benchmarks/preload_information.py " + " ".join(sys.argv[1:]), points=out)
    )


if __name__ == "__main__":
    main()
