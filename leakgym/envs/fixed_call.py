"""Calls of a compiled function whose argument types do not change: the overload is picked once.

numba's dispatcher types every argument of every call. For arrays that is a fast C path, but a
NamedTuple of arrays (the records :mod:`.episode` takes) is typed in Python, element by
element: some tens of µs a call for the episode state's thirty arrays, more than the compiled
work of a single robot. :class:`FixedCall` types the arguments on its first call, keeps the
compiled overload's entry point and calls that directly afterwards: the same machine code,
so the same bits.

The caller owes it what the dispatcher would check: every later call passes arguments of the
types of the first (dtype, dimensions, contiguity). It passes an ``anchor`` with each call,
an object that changes (by identity) whenever a long-lived argument may have changed type,
and the overload is picked again then.
"""

from __future__ import annotations


_UNSET = object()


class FixedCall:
    """``dispatcher(*args)``, with the overload of the first call's argument types reused.

    Parameters
    ----------
    dispatcher : numba.core.registry.CPUDispatcher
        An ``@numba.njit`` function (any other callable is called as it is).
    """

    __slots__ = ("_dispatcher", "_entry", "_anchor")

    def __init__(self, dispatcher) -> None:
        self._dispatcher = dispatcher
        self._entry = dispatcher
        self._anchor = _UNSET

    def __reduce__(self):
        # The entry point is machine code: a copy picks its overload again on its first call.
        return type(self), (self._dispatcher,)

    def __call__(self, anchor, *args):
        """Call with ``args``; ``anchor`` as described in the module notes."""
        if anchor is self._anchor:
            return self._entry(*args)
        dispatcher = self._dispatcher
        result = dispatcher(*args)  # compiles or loads the overload, and types the call
        overload = None
        if hasattr(dispatcher, "typeof_pyval"):  # else a plain callable (a test's stand-in), called as is
            overload = dispatcher.overloads.get(tuple(dispatcher.typeof_pyval(a) for a in args))
        # Without an exact match (the dispatcher converted a type) every call keeps dispatching.
        self._entry = dispatcher if overload is None else overload.entry_point
        self._anchor = anchor
        return result


__all__ = ["FixedCall"]
