"""int32 arithmetic modulo 2**32 for the vectorised setup (LLVM's plain i32 add, sub, mul).

numba widens integer arithmetic to 64 bits, and a vector of int64 holds half as many
lanes (AVX2 has no 64 x 64-bit multiply either).  A value computed modulo 2**32 is exact
when the true value lies in the int32 range, whatever the intermediate products were: the
setup computes a narrow triangle's edge values so (see setup.edge_at).
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic


def _wrapping(build):
    def typer(typingctx, a, b):
        if not (isinstance(a, types.Integer) and isinstance(b, types.Integer)):
            return None
        # The arguments are cast (truncated) to int32 at the call.
        sig = types.int32(types.int32, types.int32)

        def codegen(context, builder, signature, args):
            return build(builder, args[0], args[1])

        return sig, codegen

    return intrinsic(typer)


wadd = _wrapping(lambda b, x, y: b.add(x, y))
wadd.__doc__ = "(a + b) mod 2**32 as an int32 (a, b integers, truncated to int32)."
wsub = _wrapping(lambda b, x, y: b.sub(x, y))
wsub.__doc__ = "(a - b) mod 2**32 as an int32 (a, b integers, truncated to int32)."
wmul = _wrapping(lambda b, x, y: b.mul(x, y))
wmul.__doc__ = "(a * b) mod 2**32 as an int32 (a, b integers, truncated to int32)."
