"""A correctly rounded float32 fused multiply-add for the kernels (LLVM's llvm.fma.f32).

llvmpipe applies the viewport transform to the vertices a shader emits with a fused
multiply-add on CPUs that have one (every x86-64 CPU with AVX2); ``fma32`` gives the same
bits on every machine, with or without the instruction, because fma is defined as the
exact a*b + c rounded once.
"""

from __future__ import annotations

import numba as nb
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def _fma_f32(typingctx, a, b, c):
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        f32 = ir.FloatType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f32], ir.FunctionType(f32, [f32] * 3))
        return builder.call(fn, args)

    return sig, codegen


@nb.njit(cache=True, nogil=True)
def fma32(a, b, c):
    """Return float32(a * b + c) rounded once (a, b, c float32)."""
    return _fma_f32(nb.float32(a), nb.float32(b), nb.float32(c))


@intrinsic
def _select_f32(typingctx, c, a, b):
    sig = types.float32(types.boolean, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        cond, x, y = args
        cond = builder.trunc(cond, ir.IntType(1)) if cond.type != ir.IntType(1) else cond
        # freeze(y): the same value, but LLVM no longer sees it as the value loaded from
        # the address stored to, so it keeps a dense store (see select32).
        frozen = ir.instructions.Instruction(builder.block, y.type, "freeze", [y])
        builder._insert(frozen)
        return builder.select(cond, x, frozen)

    return sig, codegen


@nb.njit(cache=True, nogil=True)
def select32(c, a, b):
    """``a if c else b`` (float32), for a span loop that stores ``select32(passed, z, d)``
    back over the ``d`` it loaded: LLVM turns ``store (c ? z : load p), p`` into a masked
    store (vmaskmovps, slow on AMD Zen: it bounded the fill rate); through a freeze of
    ``b`` it stays a blend and a plain vector store."""
    return _select_f32(c, nb.float32(a), nb.float32(b))
