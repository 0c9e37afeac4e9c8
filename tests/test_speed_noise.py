"""The fit's covariance with the logged flywheel speed's resolution error (sgcmg_design._speed_noise).

Reference independent of the code under test: the sandwich A^-1 (s^2 A + d^2/12 M M^T) A^-1
assembled in NumPy from central finite differences of the fitter's residuals (``Problem.residuals_x``,
forward solves only) with respect to ln x, the phase and every logged speed sample; the code
takes reverse-mode products and never forms G.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import identification as idf
import sgcmg_jax as sj

FREE = ["friction.F_S", "friction.omega_s"]
TIGHT = idf.FitOptions(rtol=1e-11, atol=1e-11)


def _reversal():
    # 5 ms samples: 41 speed samples, so that the finite-difference G has few columns
    return idf.parse_experiment(
        {
            "label": "short reversal",
            "experiment": "reversal",
            "duration_s": 0.2,
            "sample_period_s": 0.005,
            "flywheel_speed_rpm": 4500.0,
            "drive": {"phase_rad": {"steps": [[0.0, math.pi / 2], [0.1, -math.pi / 2]]}},
            "measurement": {"speed_ripple_fraction": 0.0, "seed": 3},
        }
    )


def _residual_fn(desc, params):
    """r(ln x, phase, speed samples) in rad: the fitter's residual of the planned log."""
    base = idf.planned_data(desc)
    ts = base.ts
    values = np.array([float(sj.get_param(params, n)) for n in FREE])

    def r(dlnx, phase, speed):
        inputs = dataclasses.replace(base.inputs, flywheel_speed_rpm=sj.Signal.linear(ts, speed))
        data = dataclasses.replace(base, inputs=inputs)
        pr = idf.Problem([data], FREE, params, None, TIGHT, kind="levels", forward=True)
        x = jnp.asarray(np.concatenate([values * np.exp(dlnx), [phase]]))
        return np.asarray(pr.residuals_x(x)) * pr.scale

    return r, ts


@pytest.mark.parametrize("ripple", [0.001, 0.0])
def test_speed_noise_covariance_is_the_sandwich_of_finite_difference_jacobians(ripple):
    """With ripple the rounding error is white (M = J^T G); without, one offset for the log's
    constant speed (M = J^T G 1)."""
    import sgcmg_design as sd

    desc = idf.parse_experiment(
        dict(_reversal(), measurement=dict(_reversal()["measurement"], speed_ripple_fraction=ripple))
    )
    params = sj.paper_params()
    r, ts = _residual_fn(desc, params)
    omega0 = np.full(ts.size, 4500.0)
    p = len(FREE)

    def central(f, h):
        return (f(h) - f(-h)) / (2 * h)

    zero = np.zeros(p)
    jac = np.stack(
        [central(lambda h, i=i: r(np.eye(p)[i] * h, 0.0, omega0), 1e-4) for i in range(p)]
        + [central(lambda h: r(zero, h, omega0), 1e-4)],
        axis=1,
    )
    g = np.stack(
        [central(lambda h, k=k: r(zero, 0.0, omega0 + np.eye(ts.size)[k] * h), 0.5) for k in range(ts.size)], axis=1
    )
    s = idf.measurement_sigma(desc)
    d = 0.1
    a_inv = np.linalg.inv(jac.T @ jac)
    m = jac.T @ g if ripple > 0 else jac.T @ g.sum(axis=1, keepdims=True)
    ref_speed = a_inv @ (d**2 / 12 * m @ m.T) @ a_inv
    ref = s**2 * a_inv + ref_speed
    got = sd.speed_noise_covariance(desc, FREE, params, resolution_rpm=d, options=TIGHT)
    assert got.names == FREE
    np.testing.assert_allclose(got.speed_part, ref_speed[:p, :p], rtol=1e-2)
    np.testing.assert_allclose(got.covariance, ref[:p, :p], rtol=2e-3)
    np.testing.assert_allclose(got.white_covariance, s**2 * a_inv[:p, :p], rtol=2e-3)
    assert np.all(got.ratio > 1.0)
    # the white part is the Cramer-Rao bound of identification.information_matrix
    info = idf.information_matrix(desc, FREE, params, options=TIGHT)
    np.testing.assert_allclose(got.crlb_relative, info.crlb_relative, rtol=1e-6)


def test_speed_noise_covariance_rejects_a_bad_resolution_and_vanishes_at_zero():
    import sgcmg_design as sd

    desc = _reversal()
    with pytest.raises(ValueError, match="resolution_rpm"):
        sd.speed_noise_covariance(desc, FREE, resolution_rpm=-0.1)
    got = sd.speed_noise_covariance(desc, FREE, resolution_rpm=0.0)
    np.testing.assert_array_equal(got.speed_part, np.zeros((2, 2)))
    np.testing.assert_allclose(got.ratio, 1.0, rtol=1e-12)


def test_the_default_resolution_is_the_synthesizers(tmp_path):
    import sgcmg_design as sd

    desc = dict(_reversal(), sample_period_s=0.001)
    log = idf.synthesize(None, idf.parse_experiment(desc), tmp_path / "log")
    assert log.metadata["x_generator"]["hall_resolution_rpm"] == sd.DEFAULT_SPEED_RESOLUTION_RPM
