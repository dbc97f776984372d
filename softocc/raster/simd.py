"""The depth-only fragment stage on LANES pixels at once, written as explicit vectors.

The occlusion-query fast path (depth test only: no stencil, no color, no recording) runs
``fragment.fragment_depth`` / ``fragment.compare`` / the depth write on a block of LANES
adjacent pixels of one row.  Left to LLVM's loop vectorizer, a block this short became
masked loads and stores (vmaskmovps, microcoded on AMD Zen) or scalar code; here it is
one unaligned vector load and store, whatever the block's length is known to be.

The arithmetic is the scalar fragment stage's, lane by lane, so the bits are the same:
z = fma(dz/dy, y, fma(dz/dx, x, a0)) in float32 (llvmpipe's plane evaluation), clamped to
[0, 1] with a NaN going to 1; GL's compare (bit 0 passes on less, 1 on equal, 2 on
greater; a NaN compares false); the stored depth is z where the fragment passed and depth
writes are on, else the value loaded.  Tests compare it with the general (scalar) loop.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = 8


def _as_i1(builder: ir.IRBuilder, v: ir.Value) -> ir.Value:
    return builder.trunc(v, ir.IntType(1)) if v.type != ir.IntType(1) else v


def _splat(builder: ir.IRBuilder, v: ir.Value, n: int = LANES) -> ir.Value:
    vec = builder.insert_element(ir.Constant(ir.VectorType(v.type, n), ir.Undefined), v,
                                 ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(vec, vec, ir.Constant(ir.VectorType(ir.IntType(32), n),
                                                        [0] * n))


@intrinsic
def depth_block(typingctx, depth, off, x, lanes, y, plane, dfunc, depth_write,  # noqa: ANN001, ANN201, PLR0913
                edges):
    """Depth-test pixels x .. x+LANES-1 of row y, whose first one is element ``off`` of
    the C-contiguous float32 ``depth``; returns (fragments passed, their lane bits).

    ``lanes`` = (lo, hi): lanes lo..hi (relative to x) are candidates; ``plane`` = the
    float32 depth plane (a0, dz/dx, dz/dy); ``dfunc`` GL's compare code; ``depth_write``
    stores the passing depths.  ``edges`` is None (a span: every candidate is inside) or
    (r0, a0, r1, a1, r2, a2): lane i is inside only where every r_k + i * a_k >= 1 (the
    triangle's integer edge functions at the block's pixels, in int32).  The caller
    keeps x + LANES <= the row's width."""
    if not (isinstance(depth, types.Array) and depth.dtype == types.float32
            and depth.layout == "C"):
        return None
    with_edges = not isinstance(edges, (types.NoneType, types.Omitted))
    sig = types.UniTuple(types.int64, 2)(depth, off, x, lanes, y, plane, dfunc, depth_write,
                                         edges)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        ary, off_v, x_v, lanes_v, y_v, plane_v, dfunc_v, dw_v, edges_v = args
        f32 = ir.FloatType()
        i32 = ir.IntType(32)
        i64 = ir.IntType(64)
        vf = ir.VectorType(f32, LANES)
        vi = ir.VectorType(i32, LANES)
        lane = ir.Constant(vi, list(range(LANES)))
        arr = context.make_array(signature.args[0])(context, builder, value=ary)
        ptr = builder.gep(arr.data, [context.cast(builder, off_v, signature.args[1],
                                                  types.int64)])
        vptr = builder.bitcast(ptr, vf.as_pointer())

        # z = fma(dzdy, y, fma(dzdx, x + i, a0)), clamped: z < 1 ? z : 1, then 0 > z ? 0 : z.
        a0, dzdx, dzdy = (builder.extract_value(plane_v, k) for k in range(3))
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vf, [vf] * 3),
                                             f"llvm.fma.v{LANES}f32")
        xi = builder.add(_splat(builder, builder.trunc(x_v, i32)), lane)
        xf = builder.sitofp(xi, vf)
        yf = _splat(builder, builder.sitofp(builder.trunc(y_v, i32), f32))
        z = builder.call(fma, [_splat(builder, dzdx), xf, _splat(builder, a0)])
        z = builder.call(fma, [_splat(builder, dzdy), yf, z])
        one = ir.Constant(vf, [1.0] * LANES)
        zero = ir.Constant(vf, [0.0] * LANES)
        z = builder.select(builder.fcmp_ordered("<", z, one), z, one)
        z = builder.select(builder.fcmp_ordered(">", zero, z), zero, z)

        d = builder.load(vptr, align=4)
        func = builder.trunc(dfunc_v, i32)
        none = ir.Constant(ir.VectorType(ir.IntType(1), LANES), [0] * LANES)
        passed = none
        for bit, op in ((1, "<"), (2, "=="), (4, ">")):
            on = builder.icmp_unsigned("!=", builder.and_(func, ir.Constant(i32, bit)),
                                       ir.Constant(i32, 0))
            passed = builder.or_(passed, builder.and_(builder.fcmp_ordered(op, z, d),
                                                      _splat(builder, on)))
        lo = _splat(builder, builder.trunc(builder.extract_value(lanes_v, 0), i32))
        hi = _splat(builder, builder.trunc(builder.extract_value(lanes_v, 1), i32))
        passed = builder.and_(passed, builder.icmp_signed(">=", lane, lo))
        passed = builder.and_(passed, builder.icmp_signed("<=", lane, hi))
        if with_edges:
            for k in range(3):
                r = _splat(builder, builder.trunc(builder.extract_value(edges_v, 2 * k), i32))
                a = _splat(builder, builder.trunc(builder.extract_value(edges_v, 2 * k + 1),
                                                  i32))
                e = builder.add(r, builder.mul(lane, a))
                inside = builder.icmp_signed(">", e, ir.Constant(vi, [0] * LANES))
                passed = builder.and_(passed, inside)

        # Store z where written, else the loaded value; the freeze keeps LLVM from turning
        # the blend back into a masked store (see fma.select32).
        frozen = ir.instructions.Instruction(builder.block, vf, "freeze", [d])
        builder._insert(frozen)
        write = builder.and_(passed, _splat(builder, _as_i1(builder, dw_v)))
        builder.store(builder.select(write, z, frozen), vptr, align=4)

        bits = builder.zext(builder.bitcast(passed, ir.IntType(LANES)), i64)
        ctpop = builder.module.declare_intrinsic("llvm.ctpop", [i64], ir.FunctionType(i64, [i64]))
        count = builder.call(ctpop, [bits])
        return context.make_tuple(builder, signature.return_type, [count, bits])

    return sig, codegen
