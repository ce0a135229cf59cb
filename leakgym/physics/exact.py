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
    return x**exponent


@intrinsic
def divide(typingctx, numerators, divisors):
    """``tuple(n / d for n, d in zip(numerators, divisors))`` of two equal-length tuples of
    float64 as one vector division.

    IEEE division rounds each lane exactly as the scalar division would, so the results are
    the same bits, and the divider takes several lanes at the cost of about one or two scalar
    divisions. (Where the CPU has no such vectors, LLVM emits the scalar divisions.) Unlike
    numba's scalar division, a zero divisor gives IEEE infinities or NaN instead of raising.
    """
    if not (
        isinstance(numerators, types.UniTuple)
        and isinstance(divisors, types.UniTuple)
        and numerators.dtype == types.float64
        and divisors.dtype == types.float64
        and numerators.count == divisors.count
    ):
        return None
    lanes = numerators.count
    signature = types.UniTuple(types.float64, lanes)(numerators, divisors)

    def codegen(context, builder, sig, args):
        vector = ir.VectorType(ir.DoubleType(), lanes)
        operands = []
        for values in args:
            packed = ir.Constant(vector, ir.Undefined)
            for lane in range(lanes):
                packed = builder.insert_element(
                    packed, builder.extract_value(values, lane), ir.Constant(ir.IntType(32), lane)
                )
            operands.append(packed)
        quotient = builder.fdiv(*operands)
        out = [builder.extract_element(quotient, ir.Constant(ir.IntType(32), lane)) for lane in range(lanes)]
        return context.make_tuple(builder, sig.return_type, out)

    return signature, codegen


@register_jitable
def quotients4(x, a, b, c, d):
    """``(x / a, x / b, x / c, x / d)`` as one vector division (see ``divide``)."""
    return divide((x, x, x, x), (a, b, c, d))
