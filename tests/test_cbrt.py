"""The stiffness's cube root (``sgcmg_jax._cbrt``) against the C library's, through numpy.

References: ``numpy.cbrt`` (libm) for values, the closed-form derivative (1/3) x^(-2/3) and a
central finite difference for the tangents.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from helpers import assert_close

from sgcmg_jax._cbrt import nonnegative_cbrt


def _ulps(actual, expected):
    return np.abs(actual - expected) / np.spacing(np.abs(expected))


def test_within_two_ulp_of_libm_over_the_float_range():
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [np.geomspace(2.3e-308, 5e307, 200_001), rng.uniform(0.0, 200.0, 50_000), np.arange(1.0, 1000.0)]
    )
    y = np.asarray(jax.jit(nonnegative_cbrt)(x))
    ulp = _ulps(y, np.cbrt(x))
    assert ulp.max() <= 2.0, f"worst {ulp.max()} ulp at x={x[np.argmax(ulp)]!r}"
    # the perfect cubes of small integers come out exact
    k = np.arange(1.0, 100.0)
    assert np.array_equal(np.asarray(nonnegative_cbrt(k**3)), k)


def test_special_values_and_the_negative_domain():
    x = jnp.array([0.0, jnp.inf, jnp.nan, -1.0, -jnp.inf, -27.0])
    y = np.asarray(nonnegative_cbrt(x))
    assert y[0] == 0.0 and y[1] == np.inf
    assert np.all(np.isnan(y[2:])), y


def test_shapes_and_dtypes_pass_through():
    x = jnp.arange(1.0, 13.0).reshape(3, 4)
    y = nonnegative_cbrt(x)
    assert y.shape == (3, 4) and y.dtype == jnp.float64
    assert_close(nonnegative_cbrt(8), 2.0, rtol=0.0, what="integer input")
    y32 = nonnegative_cbrt(jnp.asarray([8.0, -1.0], jnp.float32))
    assert y32.dtype == jnp.float32 and y32[0] == 2.0 and np.isnan(y32[1])


def test_derivatives_equal_the_closed_form_and_finite_differences():
    x = jnp.array([1e-3, 0.7, 5.0, 54.0, 1e6])
    g = jax.vmap(jax.grad(nonnegative_cbrt))(x)
    assert_close(g, (1.0 / 3.0) * np.asarray(x) ** (-2.0 / 3.0), rtol=1e-14, what="d cbrt / dx")
    h = 1e-6 * np.asarray(x)
    fd = (np.cbrt(np.asarray(x) + h) - np.cbrt(np.asarray(x) - h)) / (2 * h)
    assert_close(g, fd, rtol=1e-8, what="against central differences")
    gg = jax.grad(jax.grad(nonnegative_cbrt))(2.0)
    assert_close(gg, -(2.0 / 9.0) * 2.0 ** (-5.0 / 3.0), rtol=1e-14, what="second derivative")
    # jvp and vjp agree (the custom rule is linear in the tangent)
    _, t = jax.jvp(nonnegative_cbrt, (x,), (jnp.ones_like(x),))
    assert_close(t, g, rtol=1e-15, what="jvp against grad")
