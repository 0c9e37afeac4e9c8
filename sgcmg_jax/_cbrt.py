"""The cube root of the bearing stiffness (Eq. 22), at a fraction of XLA's CPU cost.

k = (3/2) (A + B)^-1 (F_r + preload)^(1/3) is evaluated at every stage of every solver step, and
XLA's CPU backend expands ``lax.cbrt`` in float64 into a long sequence (a ``pow``-like log/exp pair
with corrections) that cost more than half of the vector field (docs/performance.md, "The vector
field's cube root").  The root here is the classic one: a seed from the float's bits (the exponent
divided by three, with Kahan's tuned constant), then two Halley steps and one Newton step (cubic,
cubic and quadratic convergence: relative error 3e-2 -> 2e-5 -> 6e-15 -> 1 ulp).  Within 2 ulp of
the C library's ``cbrt``; XLA's own is within 3.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

# bits(x^(1/3)) ~ bits(x) / 3 + (2/3) bits(1.0); this constant puts the seed within 3.2 %.
_MAGIC = 0x2A9F7893782DA1CE


@jax.custom_jvp
def nonnegative_cbrt(x: ArrayLike) -> Float[Array, "*shape"]:
    """x^(1/3) for x >= 0, elementwise; NaN for x < 0.

    float64: the seed-and-iterate root above, within 2 ulp of the C library's for x in
    [2.2e-308, 5e307] (above, the iterate's y^3 + 2x overflows); 0 and inf are returned as they are,
    and so are subnormals, which XLA's CPU code flushes to 0.  A negative x (a load that cannot be:
    the stiffness's load plus preload is never negative) and NaN give NaN.  Other float types:
    ``jnp.cbrt`` with the same NaN for x < 0.  The derivative is (1/3) x^(-2/3) =
    1 / (3 cbrt(x)^2), infinite at 0 (as ``jnp.cbrt``'s).

    Args:
        x: any shape.

    Returns:
        the cube root, the shape and float dtype of ``x``.
    """
    x = jnp.asarray(x, dtype=jnp.result_type(x, float))
    a = jnp.where(x >= 0, x, jnp.nan)
    if x.dtype != jnp.float64:
        return jnp.cbrt(a)
    bits = jax.lax.bitcast_convert_type(a, jnp.int64)
    y = jax.lax.bitcast_convert_type(bits // 3 + _MAGIC, jnp.float64)
    for _ in range(2):
        y3 = y * y * y
        y = y * ((y3 + 2.0 * a) / (2.0 * y3 + a))
    y = (2.0 * y + a / (y * y)) / 3.0
    return jnp.where((a == 0) | (a == jnp.inf), a, y)


@nonnegative_cbrt.defjvp
def _nonnegative_cbrt_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = nonnegative_cbrt(x)
    # the reciprocal once on the primal side, so a batch of tangents (jacfwd) costs multiplies
    return y, dx * (1.0 / (3.0 * y * y))
