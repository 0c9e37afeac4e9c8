"""Complete elliptic integrals of the first and second kind in JAX (scipy's parameter convention).

With the *parameter* m = k^2 (k the modulus), as in ``scipy.special.ellipk`` / ``ellipe``::

    K(m) = int_0^{pi/2} (1 - m sin^2 t)^(-1/2) dt
    E(m) = int_0^{pi/2} (1 - m sin^2 t)^(+1/2) dt

Both come from the arithmetic-geometric mean (AGM), started at a_0 = 1, b_0 = sqrt(1 - m),
c_0 = sqrt(m)::

    a_{n+1} = (a_n + b_n) / 2,   b_{n+1} = sqrt(a_n b_n),   c_{n+1} = (a_n - b_n) / 2
    K = pi / (2 a_inf)
    E = K (1 - sum_{n>=0} 2^(n-1) c_n^2)

The AGM converges quadratically, so a *fixed* number of steps (``AGM_STEPS``) reaches double
precision over the whole range used here (0 <= m <= 1 - 1e-8, and well beyond); a fixed count
keeps the functions free of data-dependent control flow, so ``jit``, ``vmap``, ``grad``,
``jacfwd`` and higher derivatives all work.  Derivatives come from differentiating the AGM
recursion itself; they agree with the closed forms

    dK/dm = (E - (1 - m) K) / (2 m (1 - m)),     dE/dm = (E - K) / (2 m)

(limits pi/8 and -pi/8 at m = 0).  Domain: m < 1 (K diverges logarithmically at m = 1, and the
derivative of b_0 = sqrt(1 - m) is infinite there).  Negative m is valid as well.

Near m = 1 the parameter itself cannot carry 1 - m accurately; ``ellipke_complementary`` takes
the complementary parameter m1 = 1 - m directly (this is what the Hertz contact solver uses, with
m1 = 1/kappa^2).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["AGM_STEPS", "ellipk", "ellipe", "ellipke", "ellipke_complementary"]

# Quadratic convergence: c_{n+1} = c_n^2 / (4 a_{n+1}).  Starting from b_0 = 1e-4 (m = 1 - 1e-8)
# c_n drops below 1e-17 after 7 steps; 10 leaves margin and costs nothing measurable.
AGM_STEPS: int = 10


# stays: jax.scipy.special has no ellipk/ellipe (jax 0.10), and scipy.special's are not traceable
def _agm_ke(m: Array, m1: Array) -> tuple[Array, Array]:
    """K and E from the AGM, given both m and m1 = 1 - m (each accurate in its own right)."""
    a = jnp.ones_like(m1)
    b = jnp.sqrt(m1)
    # Carry c_n^2 rather than c_n: c_0^2 = m needs no sqrt (whose derivative is infinite at m = 0),
    # and c_{n+1}^2 = (c_n^2)^2 / (16 a_{n+1}^2) (from a_n^2 - b_n^2 = c_n^2) never subtracts the
    # nearly equal a_n, b_n, so the small terms keep full relative accuracy and clean derivatives.
    c2 = m
    s = 0.5 * c2  # the n = 0 term 2^-1 c_0^2
    weight = 1.0  # 2^(n-1) for n = 1
    for _ in range(AGM_STEPS):
        a, b = 0.5 * (a + b), jnp.sqrt(a * b)
        c2 = c2 * c2 / (16.0 * a * a)
        s = s + weight * c2
        weight = 2.0 * weight
    K = 0.5 * jnp.pi / a
    return K, K * (1.0 - s)


def ellipke(m: ArrayLike) -> tuple[Float[Array, ...], Float[Array, ...]]:
    """(K(m), E(m)) with one shared AGM; m = k^2 (scipy's convention), elementwise, m < 1."""
    m = jnp.asarray(m, dtype=jnp.result_type(float))
    return _agm_ke(m, 1.0 - m)


def ellipke_complementary(m1: ArrayLike) -> tuple[Float[Array, ...], Float[Array, ...]]:
    """(K(1 - m1), E(1 - m1)) from the complementary parameter m1 = 1 - m > 0, elementwise.

    Keeps full relative accuracy of sqrt(m1) (hence of K) where m is close to 1, e.g. for an
    elongated Hertz contact ellipse with m1 = 1/kappa^2.  ``ellipke_complementary(m1)[0]`` is
    scipy's ``ellipkm1(m1)``.
    """
    m1 = jnp.asarray(m1, dtype=jnp.result_type(float))
    return _agm_ke(1.0 - m1, m1)


def ellipk(m: ArrayLike) -> Float[Array, ...]:
    """Complete elliptic integral of the first kind, K(m) = int_0^{pi/2} dt / sqrt(1 - m sin^2 t).

    m = k^2 (scipy.special.ellipk convention), elementwise, m < 1; K = pi / (2 AGM(1, sqrt(1-m))).
    Differentiable: dK/dm = (E - (1 - m) K) / (2 m (1 - m)).
    """
    return ellipke(m)[0]


def ellipe(m: ArrayLike) -> Float[Array, ...]:
    """Complete elliptic integral of the second kind, E(m) = int_0^{pi/2} sqrt(1 - m sin^2 t) dt.

    m = k^2 (scipy.special.ellipe convention), elementwise, m < 1;
    E = K (1 - sum_n 2^(n-1) c_n^2) from the AGM.  Differentiable: dE/dm = (E - K) / (2 m).
    """
    return ellipke(m)[1]
