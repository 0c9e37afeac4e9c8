"""The commands' figures read on their own: every axis that shows numbers names its quantity and its
unit ("time (s)"), or is one of the pure numbers listed here; no axis carries a bare power-of-ten
offset; the shared style's unit helpers (``sgcmg_cli._common``).  The figures are built from small
made-up inputs (no simulation, no fit), so this runs in seconds."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from sgcmg_cli._common import axis_label, pyplot, unit_scale

# axis labels that are pure numbers by design (no unit to give)
PURE = (
    "iteration",  # optimiser iterations
    "correlation coefficient",  # the fit's correlation matrix (its colour bar)
    "criterion log det F, less the penalty",  # experiment design: a logarithm of relative information
    r"likelihood ratio $2\,\Delta C/(s^2\tau)$",  # profile likelihood statistic
)
UNIT = re.compile(r"\([^()]*\S[^()]*\)$")  # "quantity (unit)": a unit in parentheses at the end


def _axes(fig):
    """Every visible Axes of ``fig``, its subfigures' too."""
    seen, out = set(), []
    stack = [fig]
    while stack:
        f = stack.pop()
        for ax in f.axes:
            if id(ax) not in seen and ax.get_visible():
                seen.add(id(ax))
                out.append(ax)
        stack.extend(getattr(f, "subfigs", []))
    return out


def _numeric(labels) -> bool:
    """Whether tick labels show numbers (not names: a categorical axis needs no axis label)."""
    text = [t.get_text() for t in labels if t.get_visible() and t.get_text()]
    # mathtext ticks: "$\\mathdefault{10^{-6}}$", "$\\mathdefault{2\\times10^{-1}}$"
    bare = [re.sub(r"\\mathdefault|\\times|[${}^\u2212\s]", "", s) for s in text]
    return bool(text) and all(re.fullmatch(r"[\d.,+\-]+", s) for s in bare)


def check_figure(fig) -> list[str]:
    """The problems of ``fig``: an axis with numbers and no "quantity (unit)" label (nor a listed
    pure number), an offset or multiplier text (a power of ten the label does not carry)."""
    fig.canvas.draw()
    bad = []
    for ax in _axes(fig):
        for name, axis, ticks in (("x", ax.xaxis, ax.get_xticklabels()), ("y", ax.yaxis, ax.get_yticklabels())):
            if not axis.get_visible() or not _numeric(ticks):
                continue
            label = axis.get_label_text()
            where = f"{ax.get_title() or '?'} ({name})"
            if not label:
                bad.append(f"{where}: no label")
            elif not UNIT.search(label) and label not in PURE:
                bad.append(f"{where}: {label!r} has no unit")
            if axis.get_offset_text().get_text():
                bad.append(f"{where}: offset {axis.get_offset_text().get_text()!r} beside {label!r}")
    pyplot().close(fig)
    return bad


# -- the helpers ------------------------------------------------------------------------------------
def test_axis_label():
    assert axis_label("time", "s") == "time (s)"
    assert axis_label("iteration") == "iteration"


@pytest.mark.parametrize(
    ("values", "unit", "factor", "scaled"),
    [
        ([3e-6, -1e-6], "rad", 1e6, "\u00b5rad"),
        ([5e-3], "rad", 1e3, "mrad"),
        ([2e-8], "m", 1e9, "nm"),
        ([4e-4], "rad/s", 1e6, "\u00b5rad/s"),  # ticks 1 .. 999: 400 urad/s
        ([2e-3], "N m/rad", 1e3, "mN m/rad"),
        ([0.5], "rad", 1.0, "rad"),  # no prefix needed
        ([3e-6], "deg/s", 1.0, "deg/s"),  # not an SI unit to prefix
        ([3e-6], "", 1.0, ""),
        ([0.0, np.nan], "rad", 1.0, "rad"),  # nothing finite and non-zero
    ],
)
def test_unit_scale(values, unit, factor, scaled):
    f, u = unit_scale(values, unit)
    assert u == scaled and f == pytest.approx(factor)


def test_the_models_name_their_channels_units():
    import dataclasses

    from identification import AxisLog
    from identification.models import AxisFitModel, LogData, SGCMGFitModel

    def data(log) -> LogData:
        return LogData(log=log, inputs=None, ts=np.zeros(1), targets={}, scales={}, init=np.zeros(2), label="")

    assert SGCMGFitModel().channel_unit("angle", data(None)) == "rad"
    model = AxisFitModel("coulomb", closed_loop=True)
    for axis, pos, force in (("linear", "m", "N"), ("rotary", "rad", "N m")):
        # the log's own unit properties, the rest of it unused
        fields: dict[str, Any] = dict.fromkeys((f.name for f in dataclasses.fields(AxisLog)), None)
        fields["axis"] = axis
        log = AxisLog(**fields)
        assert [model.channel_unit(c, data(log)) for c, _ in model.channels("levels")] == [pos, force]


# -- the figures ----------------------------------------------------------------------------------
def _fake_fit(n_logs=2):
    """What the fit's figures read of a ``FitResult``, made up: logs of a gimbal angle (rad) with
    a residual of ~1 urad, a diagnosed line, two stages in the cost history."""
    rng = np.random.default_rng(0)
    ts = np.arange(400) * 1e-3
    logs, diag = [], []
    for k in range(n_logs):
        meas = 0.1 * ts + 2e-6 * np.sin(2 * np.pi * 75 * ts) + 1e-6 * rng.standard_normal(ts.size)
        fitted = 0.1 * ts
        ch = SimpleNamespace(unit="rad", measured=meas, fitted=fitted, residual=fitted - meas)
        logs.append(SimpleNamespace(ts=ts, label=f"log{k}", path=f"data/logs/log{k}.csv", channels={"angle": ch}))
        diag.append(dict(log=f"log{k}", channel="angle", noise_floor=1e-6, peaks=[dict(frequency_Hz=75.0, harmonic=1)]))
    return SimpleNamespace(
        logs=logs,
        units={"friction.sigma0": "N", "friction.F_S": "N", "bearing.preload": "N"},
        u=None,
        diagnostics=dict(logs=diag),
        names=["friction.sigma0", "friction.F_S", "bearing.preload"],
        correlation=np.array([[1.0, 0.9, -0.2], [0.9, 1.0, 0.1], [-0.2, 0.1, 1.0]]),
        history=[40.0, 3.0, 1.2, 900.0, 20.0, 5.0],
        history_iterations=[0, 10, 20, 20, 30, 35],
        history_stages=["increments"] * 3 + ["levels"] * 3,
        iterations=35,
        identifiability={},
    )


def _figures():
    """(name, figure builder) of every command's figures, from small made-up inputs."""
    from sgcmg_cli import campbell, design, design_experiment, fit, simulate, stiffness

    ts = np.linspace(0, 0.05, 51)
    rpm = np.linspace(0, 6000, 7)
    res_c = dict(backward_Hz=50 - rpm / 400, forward_Hz=50 + rpm / 300, excitation_1x_Hz=rpm / 60)
    points = [SimpleNamespace(rpm=r, label=f"{r} rpm, 8 deg/s") for r in (4000, 6000, 5000)]
    f = np.linspace(0, 500, 251)
    spectra = [{"start": (f, 0.1 / (1 + f)), "rounded optimum": (f, 0.05 / (1 + f))} for _ in points]
    sens = [
        dict(name="bearing.preload", elasticity=0.4, elasticity_fd=0.41),
        dict(name="loop.kp", elasticity=-0.1, elasticity_fd=-0.1),
    ]
    return [
        ("fit logs", lambda: fit._logs_figure(_fake_fit())),
        ("fit summary", lambda: fit._summary_figure(_fake_fit())),
        ("campbell", lambda: campbell.campbell_figure(rpm, res_c, title="Campbell diagram")),
        (
            "stiffness",
            lambda: stiffness.stiffness_figure(rpm, "flywheel speed (rpm)", {"a": 1e3 + rpm, "b": rpm}, title="k"),
        ),
        (
            "simulate",
            lambda: simulate.simulation_figure(
                ts,
                0.1 + 1e-3 * np.sin(300 * ts),
                2e-6 * np.sin(900 * ts),
                1e-6 * np.cos(900 * ts),
                np.full(ts.size, 151.2),
                title="coupled model",
            ),
        ),
        (
            "design history",
            lambda: design.history_figure([dict(iteration=i, objective=2 - 0.1 * i) for i in range(4)], title="J"),
        ),
        ("design sensitivities", lambda: design.sensitivities_figure(sens, mode="reverse mode")),
        ("design spectra", lambda: design.spectra_figure(points, spectra)),
        ("experiment schedule", _schedule),
        (
            "experiment information",
            lambda: design_experiment.information_figure(
                ["friction.F_S", "friction.sigma0"], [0.2, 0.05], [0.02, 0.01], [1.0, 2.0, 2.5], "D"
            ),
        ),
    ]


def _schedule():
    import sgcmg_design as sd
    from sgcmg_cli.design_experiment import schedule_figure

    limits = sd.ScheduleLimits(gimbal_rate_rad_s=2.0)
    schedule = sd.Schedule(2, 2, 0.1, limits)
    rates = [np.linspace(-1.5, 1.5, 100), np.linspace(1.0, -1.0, 100)]
    return schedule_figure(schedule, schedule.start_values(), rates)


@pytest.mark.parametrize(("name", "build"), _figures(), ids=[n for n, _ in _figures()])
def test_every_axis_names_its_quantity_and_unit(name, build):
    assert check_figure(build()) == []


def test_the_fit_figures_carry_the_channels_unit_and_mark_the_stage_change():
    from sgcmg_cli.fit import _logs_figure, _summary_figure

    fig = _logs_figure(_fake_fit(1))
    labels = {ax.get_ylabel() for ax in _axes(fig)}
    # the residuals of ~1e-6 rad read in microradians, the rate in rad/s
    assert {"residual (\u00b5rad)", "gimbal rate (rad/s)", "residual amplitude (\u00b5rad)"} <= labels, labels
    pyplot().close(fig)
    fig = _summary_figure(_fake_fit())
    cost = fig.axes[1]
    assert cost.get_xlabel() == "iteration"
    # one line per stage, and the stage change at iteration 20 marked
    assert [str(ln.get_label()) for ln in cost.get_lines() if not str(ln.get_label()).startswith("_")][:2] == [
        "stage 1: increments (sample-to-sample differences)",
        "stage 2: levels (the samples)",
    ]
    assert any(math.isclose(np.ravel(ln.get_xdata())[0], 20) and ln.get_linestyle() == "--" for ln in cost.get_lines())
    pyplot().close(fig)


def test_the_profile_figure_names_its_axes(monkeypatch, tmp_path):
    import sgcmg_cli._common as common
    from sgcmg_cli.profile_plot import plot_profiles

    made = []
    monkeypatch.setattr(common, "savefig", lambda fig, path, announce=True: made.append(fig))
    res = _fake_fit()
    res.units["friction.sigma0"] = "N/m"  # sigma0's 1e5 N/m read in kN/m, not with a x10^5
    xs = np.linspace(1e5, 3e5, 9)
    res.identifiability = dict(
        profiles={
            "friction.sigma0": dict(
                curve=dict(values=list(xs), statistic=list(4 * (xs / 1e5 - 2) ** 2)),
                threshold=3.84,
                interval=[1.1e5, None],  # open above
                value=2e5,
                coordinate="log",
                status="open above",
            )
        },
        intervals={"friction.sigma0": dict(wald=[1e5, 3e5])},
    )
    assert plot_profiles(res, tmp_path / "p.png")
    assert len(made) == 1
    assert made[0].axes[0].get_xlabel() == "friction.sigma0 (kN/m)"
    assert check_figure(made[0]) == []
