"""Exact shortcuts of libm calls for the arguments the kernel meets most (same results, fewer calls)."""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic, register_jitable


@register_jitable
def power(x, exponent):
    """``x ** exponent``, without the ``pow`` call when ``exponent`` is 1 (``x ** 1`` is ``x``
    exactly; the v0 roughness law, the v1 FSR curve and seal pressure law use it)."""
    if exponent == 1.0:
        return x
    return x ** exponent


@intrinsic
def quotients4(typingctx, x, a, b, c, d):
    """``(x / a, x / b, x / c, x / d)`` of float64s as one 4-lane vector division.

    IEEE division rounds each lane exactly as the scalar division would, so the results are
    the same bits; the divider takes the four at the cost of about two scalar ones. (Where the
    CPU has no such vectors, LLVM emits the four scalar divisions.) Unlike numba's scalar
    division, a zero divisor gives IEEE infinities or NaN instead of raising.
    """
    if not all(t == types.float64 for t in (x, a, b, c, d)):
        return None
    signature = types.UniTuple(types.float64, 4)(types.float64, types.float64, types.float64, types.float64,
                                                 types.float64)

    def codegen(context, builder, sig, args):
        vector = ir.VectorType(ir.DoubleType(), 4)
        numerator = ir.Constant(vector, ir.Undefined)
        divisor = ir.Constant(vector, ir.Undefined)
        for lane, value in enumerate(args[1:]):
            numerator = builder.insert_element(numerator, args[0], ir.Constant(ir.IntType(32), lane))
            divisor = builder.insert_element(divisor, value, ir.Constant(ir.IntType(32), lane))
        quotient = builder.fdiv(numerator, divisor)
        lanes = [builder.extract_element(quotient, ir.Constant(ir.IntType(32), lane)) for lane in range(4)]
        return context.make_tuple(builder, sig.return_type, lanes)

    return signature, codegen
