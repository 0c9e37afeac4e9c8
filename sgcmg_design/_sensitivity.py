"""Sensitivities of a study's objective at a design, in relative units, checked and ranked.

For each variable x_i the elasticity ``e_i = d ln J / d ln x_i = (x_i / J) dJ/dx_i``: the
relative change of the objective per relative change of the variable (e_i = -0.5: 1 % more x_i,
0.5 % less J), comparable across units.  The derivative (the study's forward or reverse mode)
is checked against central finite differences in ln x, ``(J(x_i e^h) - J(x_i e^-h)) / (2 h J)``:
error O(h^2) plus the solver's noise over ``h``.  Default h = 1e-5: the worst-case fluctuation at
6000 rpm curves so strongly in the groove curvatures and the bearing spacing that h = 1e-3 lies
outside the linear range, while the solver's noise (~rtol relative) over h = 1e-5 stays ~1e-3
(the step scan: docs/design.md, "Sensitivities").  A variable at which the objective has a kink (a change
of the sample that carries the peak of ``fluctuation_amplitude``) shows a disagreement: that is
reported, not hidden.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._study import Study, variable_unit


def sensitivities(study: Study, values: Mapping[str, float] | None = None, *, h: float = 1e-5) -> list[dict[str, Any]]:
    """Ranked sensitivities of the objective at ``values``, each checked against finite differences.

    The elasticity is x dJ/dx / J (from the gradient); ``elasticity_fd`` its central difference in
    ln x, (J(x e^h) - J(x e^-h)) / (2 h J).  Costs one value-and-gradient evaluation plus two per
    variable (the finite differences reuse the same compiled program).

    Args:
        study: the ``Study``.
        values: the design, {variable name: value} (default: the study's start, the base design).
        h: the finite-difference step in ln x (default 1e-5).

    Returns:
        A list, largest |elasticity| first, of ``{name, value, unit, dJ_dx, elasticity,
        elasticity_fd, abs_error}``; ``abs_error``: |elasticity - elasticity_fd|.
    """
    vals = {n: float(v) for n, v in (values or study.start_values()).items()}
    ev = study.evaluate(vals)
    j = ev.objective
    rows = []
    for i, n in enumerate(study.names):
        x = vals[n]
        up = study.evaluate({**vals, n: x * np.exp(h)}).objective
        dn = study.evaluate({**vals, n: x * np.exp(-h)}).objective
        e_fd = (up - dn) / (2 * h * j)
        e = x * float(ev.gradient[i]) / j
        rows.append(
            dict(
                name=n,
                value=x,
                unit=variable_unit(n),
                dJ_dx=float(ev.gradient[i]),
                elasticity=e,
                elasticity_fd=float(e_fd),
                abs_error=float(abs(e - e_fd)),
            )
        )
    rows.sort(key=lambda r: -abs(r["elasticity"]))
    return rows
