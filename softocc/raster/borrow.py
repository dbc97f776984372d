"""Borrowed array views for the kernels' internal calls.

Numba reference-counts every array a compiled function receives or makes (an atomic
increment and decrement of its memory block per call and per view).  A draw makes dozens
of such calls (clipping, setup, rasterization) on arrays its caller keeps alive for the
whole draw, and the atomics were half the time of a small draw.  ``borrow(a)`` returns the
same view of the same memory without an owner (no memory block, no parent object): numba
skips the counting of such an array, as it does for ``numba.carray`` views.  A borrowed
view must not outlive the array it came from; the kernels never return or store one.

Numba still calls its counting functions on such views (on a null memory block: a call
that does nothing), twice per array argument of every compiled call that is not inlined.
The kernels that allocate no array are compiled with ``NO_ALLOC``, numba's runtime off:
they make no such calls at all (a tenth of the time of a small draw), and numba refuses
to compile one that would allocate.  Entry points called from Python keep the runtime
(unboxing a NumPy array needs it).
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# numba.njit options of the kernels that allocate no array (see above).
NO_ALLOC = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}


@intrinsic
def _borrow(typingctx, a):
    if not isinstance(a, types.Array):
        return None
    sig = a(a)

    def codegen(context, builder, signature, args):
        ary = context.make_array(a)(context, builder, value=args[0])
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()

    return sig, codegen


# Called from kernels only (an intrinsic is expanded in place: no call, no counting).
borrow = _borrow


@intrinsic
def address_ptr(typingctx, addr):
    """The int64 address ``addr`` as a void pointer, for ``numba.carray`` views of arrays
    whose addresses a caller packed into an int64 vector (unowned, as borrowed views are:
    the caller keeps the arrays alive for the whole call)."""
    if not isinstance(addr, types.Integer):
        return None
    sig = types.voidptr(addr)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen
