"""Arrays without reference counts for the kernel's inner loops (same data, same results).

Numba counts references to an array's memory with atomic increments and decrements. Inside
the substep loop, every array passed to an inlined function costs such a pair wherever the
function branches, and the shared ``model`` vector's count is one cache line that every thread
writes: profiled, the counting took over a third of a substep. ``borrowed`` gives a view of
the same memory with no owner to count (a null ``meminfo``); numba then skips the counting.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def borrowed(typingctx, array):
    """``array`` itself (same data, shape, strides), without its reference count.

    The view must not outlive ``array``: use it only within the call that holds ``array``,
    and never return it to Python.
    """
    if not isinstance(array, types.Array):
        return None

    def codegen(context, builder, sig, args):
        view = cgutils.create_struct_proxy(sig.args[0])(context, builder, value=args[0])
        view.meminfo = ir.Constant(view.meminfo.type, None)
        view.parent = ir.Constant(view.parent.type, None)
        return view._getvalue()

    return array(array), codegen
