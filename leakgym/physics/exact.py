"""Exact shortcuts of libm calls for the arguments the kernel meets most (same results, fewer calls)."""

from __future__ import annotations

from numba.extending import register_jitable


@register_jitable
def power(x, exponent):
    """``x ** exponent``, without the ``pow`` call when ``exponent`` is 1 (``x ** 1`` is ``x``
    exactly; the v0 roughness law, the v1 FSR curve and seal pressure law use it)."""
    if exponent == 1.0:
        return x
    return x ** exponent
