"""The depth-only fragment stage on LANES pixels at once, written as explicit vectors.

The occlusion-query fast path (depth test only: no stencil, no color, no recording) runs
``fragment.fragment_depth`` / ``fragment.compare`` / the depth write on blocks of LANES
adjacent pixels of one row.  Left to LLVM's loop vectorizer, a short block became masked
loads and stores (vmaskmovps, microcoded on AMD Zen) or scalar code; here each block is
one unaligned vector load and store.  One block body (``_block``) serves both kernels:
``depth_block`` (one block, optionally tested against a triangle's edge functions) and
``depth_span`` (a whole span: full blocks unmasked, the last one masked).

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
_F32 = ir.FloatType()
_I1 = ir.IntType(1)
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_VF = ir.VectorType(_F32, LANES)
_VI = ir.VectorType(_I32, LANES)
_VB = ir.VectorType(_I1, LANES)
_LANE = ir.Constant(_VI, list(range(LANES)))
_NONE = ir.Constant(_VB, [0] * LANES)


def _as_i1(builder: ir.IRBuilder, v: ir.Value) -> ir.Value:
    return builder.trunc(v, _I1) if v.type != _I1 else v


def _splat(builder: ir.IRBuilder, v: ir.Value) -> ir.Value:
    vec = builder.insert_element(ir.Constant(ir.VectorType(v.type, LANES), ir.Undefined), v,
                                 ir.Constant(_I32, 0))
    return builder.shuffle_vector(vec, vec, ir.Constant(_VI, [0] * LANES))


def _is_depth(depth: types.Type) -> bool:
    return (isinstance(depth, types.Array) and depth.dtype == types.float32
            and depth.layout == "C")


class _Row:
    """What every block of one row shares, as vectors (built once per call)."""

    def __init__(self, context, builder: ir.IRBuilder, aryty, ary, y_v, plane_v,
                 dfunc_v, dw_v, plane_ty) -> None:
        self.data = context.make_array(aryty)(context, builder, value=ary).data
        a0, dzdx, dzdy = (builder.extract_value(plane_v, k) for k in range(3))
        self.a0, self.dzdx, self.dzdy = (_splat(builder, v) for v in (a0, dzdx, dzdy))
        self.y = _splat(builder, builder.sitofp(builder.trunc(y_v, _I32), _F32))
        # A multisampled plane (a0, dz/dx, dz/dy, sx, sy): the depth at the sample, the
        # pixel indices plus its offsets (exact in float32); the row's y carries sy.
        self.sx = None
        if len(plane_ty) == 5:
            self.sx = _splat(builder, builder.extract_value(plane_v, 3))
            self.y = builder.fadd(self.y, _splat(builder, builder.extract_value(plane_v, 4)))
        func = builder.trunc(dfunc_v, _I32)
        self.on = [_splat(builder, builder.icmp_unsigned("!=", builder.and_(func, ir.Constant(
            _I32, bit)), ir.Constant(_I32, 0))) for bit in (1, 2, 4)]
        self.write = _as_i1(builder, dw_v)
        self.fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VF, [_VF] * 3),
                                                  f"llvm.fma.v{LANES}f32")


def _xf(builder: ir.IRBuilder, x: ir.Value) -> ir.Value:
    """Pixel indices x..x+LANES-1 (x an int64 scalar) as a float32 vector."""
    return builder.sitofp(builder.add(_splat(builder, builder.trunc(x, _I32)), _LANE), _VF)


def _xs(builder: ir.IRBuilder, row: _Row, x: ir.Value) -> ir.Value:
    """Where the plane is evaluated for pixels x..x+LANES-1 (x an int64 scalar): their
    indices as float32, plus the sample's x offset on a multisampled plane (exact; a span
    carries this vector from block to block, so the offset costs nothing per block)."""
    xf = _xf(builder, x)
    return xf if row.sx is None else builder.fadd(xf, row.sx)


def _inner(builder: ir.IRBuilder, row: _Row, xf: ir.Value) -> ir.Value:
    """fma(dz/dx, x, a0) at ``xf`` (see _xs): the plane's x part, the same on every row."""
    return builder.call(row.fma, [row.dzdx, xf, row.a0])


def _block(builder: ir.IRBuilder, row: _Row, off: ir.Value, inner: ir.Value, yf: ir.Value,
           mask: ir.Value | None, write: bool | None) -> ir.Value:
    """Depth-test the pixels whose plane x part is ``inner`` (see _inner) on the row
    ``yf`` (a float32 vector; element ``off`` of the depth array onwards) where ``mask``
    (<LANES x i1>, None: every lane) allows; return the pass mask.  The passing depths
    are stored when ``write`` is True, never when False, and as the row's depth_write
    says when None (a branch: no blend of a runtime flag into the mask)."""
    vptr = builder.bitcast(builder.gep(row.data, [off]), _VF.as_pointer())
    z = builder.call(row.fma, [row.dzdy, yf, inner])
    one = ir.Constant(_VF, [1.0] * LANES)
    zero = ir.Constant(_VF, [0.0] * LANES)
    z = builder.select(builder.fcmp_ordered("<", z, one), z, one)
    z = builder.select(builder.fcmp_ordered(">", zero, z), zero, z)
    d = builder.load(vptr, align=4)
    passed = _NONE
    for on, op in zip(row.on, ("<", "==", ">"), strict=True):
        passed = builder.or_(passed, builder.and_(builder.fcmp_ordered(op, z, d), on))
    if mask is not None:
        passed = builder.and_(passed, mask)
    if write is False:
        return passed
    # Store z where passed, else the loaded value; the freeze keeps LLVM from turning
    # the blend back into a masked store (see fma.select32).
    frozen = ir.instructions.Instruction(builder.block, _VF, "freeze", [d])
    builder._insert(frozen)
    if write is None:
        with builder.if_then(row.write):
            builder.store(builder.select(passed, z, frozen), vptr, align=4)
    else:
        builder.store(builder.select(passed, z, frozen), vptr, align=4)
    return passed


def _lane_range(builder: ir.IRBuilder, lo: ir.Value, hi: ir.Value) -> ir.Value:
    """Lanes lo..hi (int64 scalars, relative to the block's first pixel)."""
    lo = _splat(builder, builder.trunc(lo, _I32))
    hi = _splat(builder, builder.trunc(hi, _I32))
    return builder.and_(builder.icmp_signed(">=", _LANE, lo), builder.icmp_signed("<=", _LANE, hi))


def _phi(builder: ir.IRBuilder, ty: ir.Type, incoming: list) -> ir.Value:
    """A phi of ``ty`` joining (value, block) pairs."""
    phi = builder.phi(ty)
    for value, block in incoming:
        phi.add_incoming(value, block)
    return phi


def _reduce(builder: ir.IRBuilder, acc: ir.Value) -> ir.Value:
    """The int64 sum of an int32 count vector."""
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_I32, [_VI]),
                                        f"llvm.vector.reduce.add.v{LANES}i32")
    return builder.zext(builder.call(fn, [acc]), _I64)


def _count(builder: ir.IRBuilder, passed: ir.Value) -> tuple[ir.Value, ir.Value]:
    bits = builder.zext(builder.bitcast(passed, ir.IntType(LANES)), _I64)
    ctpop = builder.module.declare_intrinsic("llvm.ctpop", [_I64], ir.FunctionType(_I64, [_I64]))
    return builder.call(ctpop, [bits]), bits


def _edge_lanes(builder: ir.IRBuilder, edges: ir.Value, stride: int) -> list[ir.Value]:
    """Each edge's values r + i * a at lanes i (int32 vectors), from ``edges`` holding
    (r, a, ...) every ``stride`` fields."""
    out = []
    for k in range(3):
        r, a = (_splat(builder, builder.trunc(builder.extract_value(edges, stride * k + j), _I32))
                for j in (0, 1))
        out.append(builder.add(r, builder.mul(_LANE, a)))
    return out


def _inside(builder: ir.IRBuilder, edges: list[ir.Value]) -> ir.Value:
    """Lanes where every edge value is >= 1."""
    zero = ir.Constant(_VI, [0] * LANES)
    inside = builder.icmp_signed(">", edges[0], zero)
    for e in edges[1:]:
        inside = builder.and_(inside, builder.icmp_signed(">", e, zero))
    return inside


@intrinsic
def depth_block(typingctx, depth, off, x, lanes, y, plane, dfunc, depth_write,
                edges):
    """Depth-test pixels x .. x+LANES-1 of row y, whose first one is element ``off`` of
    the C-contiguous float32 ``depth``; returns (fragments passed, their lane bits).

    ``lanes`` = (lo, hi): lanes lo..hi (relative to x) are candidates; ``plane`` = the
    float32 depth plane (a0, dz/dx, dz/dy); ``dfunc`` GL's compare code; ``depth_write``
    stores the passing depths (a 5-tuple plane (a0, dz/dx, dz/dy, sx, sy) evaluates the
    depth at offset (sx, sy) from each pixel index: a multisampled sample plane).
    ``edges`` is None (every candidate is inside) or
    (r0, a0, r1, a1, r2, a2): lane i is inside only where every r_k + i * a_k >= 1 (the
    triangle's integer edge functions at the block's pixels, in int32).  The caller
    keeps x + LANES <= the row's width."""
    if not _is_depth(depth):
        return None
    with_edges = not isinstance(edges, (types.NoneType, types.Omitted))
    sig = types.UniTuple(types.int64, 2)(depth, off, x, lanes, y, plane, dfunc, depth_write,
                                         edges)

    def codegen(context, builder, signature, args):
        ary, off_v, x_v, lanes_v, y_v, plane_v, dfunc_v, dw_v, edges_v = args
        row = _Row(context, builder, signature.args[0], ary, y_v, plane_v, dfunc_v, dw_v,
                   signature.args[5])
        mask = _lane_range(builder, builder.extract_value(lanes_v, 0),
                           builder.extract_value(lanes_v, 1))
        if with_edges:
            mask = builder.and_(mask, _inside(builder, _edge_lanes(builder, edges_v, 2)))
        passed = _block(builder, row, off_v, _inner(builder, row, _xs(builder, row, x_v)),
                        row.y, mask, None)
        return context.make_tuple(builder, signature.return_type, _count(builder, passed))

    return sig, codegen


@intrinsic
def depth_span(typingctx, depth, row_off, lo, hi, y, plane, dfunc, depth_write):
    """Depth-test pixels lo..hi of row y (lo <= hi; the row starts at element ``row_off``
    of the C-contiguous float32 ``depth``, at least LANES wide), ``plane``, ``dfunc``,
    ``depth_write`` as in depth_block; returns the number of fragments that passed.

    Full blocks from lo run unmasked; the rest is one block, moved left if need be to end
    inside the row, its lanes outside the span masked off (no pixel is tested twice)."""
    if not _is_depth(depth):
        return None
    sig = types.int64(depth, row_off, lo, hi, y, plane, dfunc, depth_write)

    def codegen(context, builder, signature, args):
        ary, row_off_v, lo_v, hi_v, y_v, plane_v, dfunc_v, dw_v = args
        row = _Row(context, builder, signature.args[0], ary, y_v, plane_v, dfunc_v, dw_v,
                   signature.args[5])
        width = builder.extract_value(context.make_array(signature.args[0])(
            context, builder, value=ary).shape, 1)
        end = builder.add(hi_v, ir.Constant(_I64, 1))
        # One loop with the stores, one without: the flag is tested once per span.
        results = []
        with builder.if_else(row.write) as (writes, reads):
            for branch, write in ((writes, True), (reads, False)):
                with branch:
                    results.append((_span_loop(builder, row, row_off_v, lo_v, hi_v, end,
                                               width, write), builder.block))
        return _phi(builder, _I64, results)

    return sig, codegen


def _span_loop(builder: ir.IRBuilder, row: _Row, row_off: ir.Value, lo: ir.Value,
               hi: ir.Value, end: ir.Value, width: ir.Value, write: bool) -> ir.Value:
    """depth_span's blocks: full blocks from lo while they fit before ``end`` = hi + 1
    (the x vector carried and stepped, the count kept as a vector), then the rest as one
    masked block; a span shorter than a block goes straight to that block.  Returns the
    count (int64)."""
    step = ir.Constant(_I64, LANES)
    stepf = ir.Constant(_VF, [float(LANES)] * LANES)
    first = _xs(builder, row, lo)
    entry = builder.block
    body = builder.append_basic_block("span.body")
    tail = builder.append_basic_block("span.tail")
    last = builder.append_basic_block("span.last")
    out = builder.append_basic_block("span.out")
    builder.cbranch(builder.icmp_signed("<=", builder.add(lo, step), end), body, last)

    builder.position_at_end(body)
    x = builder.phi(_I64)
    xf = builder.phi(_VF)
    acc = builder.phi(_VI)
    x.add_incoming(lo, entry)
    xf.add_incoming(first, entry)
    acc.add_incoming(ir.Constant(_VI, [0] * LANES), entry)
    passed = _block(builder, row, builder.add(row_off, x), _inner(builder, row, xf), row.y,
                    None, write)
    acc_next = builder.sub(acc, builder.sext(passed, _VI))
    x_next = builder.add(x, step)
    acc.add_incoming(acc_next, builder.block)
    x.add_incoming(x_next, builder.block)
    xf.add_incoming(builder.fadd(xf, stepf), builder.block)  # exact: indices < 2**24
    builder.cbranch(builder.icmp_signed("<=", builder.add(x_next, step), end), body, tail)

    builder.position_at_end(tail)
    total = _reduce(builder, acc_next)
    builder.cbranch(builder.icmp_signed("<", x_next, end), last, out)

    builder.position_at_end(last)
    xl = _phi(builder, _I64, [(lo, entry), (x_next, tail)])
    before = _phi(builder, _I64, [(ir.Constant(_I64, 0), entry), (total, tail)])
    xb = builder.sub(width, step)
    xb = builder.select(builder.icmp_signed("<", xl, xb), xl, xb)
    mask = _lane_range(builder, builder.sub(xl, xb), builder.sub(hi, xb))
    passed = _block(builder, row, builder.add(row_off, xb),
                    _inner(builder, row, _xs(builder, row, xb)), row.y, mask, write)
    last_total = builder.add(before, _count(builder, passed)[0])
    last_end = builder.block
    builder.branch(out)

    builder.position_at_end(out)
    return _phi(builder, _I64, [(total, tail), (last_total, last_end)])


@intrinsic
def depth_rows(typingctx, depth, x, lanes, rows, plane, dfunc, depth_write, edges):
    """A narrow triangle's block, pixels x .. x+LANES-1 (x + LANES <= the row width), on
    rows rows[0] .. rows[1]: lanes lanes[0] .. lanes[1] (relative to x) that are inside
    every edge, ``edges`` = (r0, a0, b0, r1, a1, b1, r2, a2, b2): value r_k + i a_k at lane
    i of the first row, + b_k per row (int32), below 2**28 in magnitude on every lane and
    row (as the setup makes them for the block path).  ``plane``, ``dfunc``,
    ``depth_write`` as in depth_block.  Returns the number of fragments that passed.  The
    plane's x part and the edge values (the lane range folded into the first edge's) are
    vectors carried from row to row; one loop with the depth stores and one without (the
    flag tested once, not per row)."""
    if not _is_depth(depth):
        return None
    sig = types.int64(depth, x, lanes, rows, plane, dfunc, depth_write, edges)

    def codegen(context, builder, signature, args):
        ary, x_v, lanes_v, rows_v, plane_v, dfunc_v, dw_v, edges_v = args
        y0, y1 = (builder.extract_value(rows_v, k) for k in (0, 1))
        row = _Row(context, builder, signature.args[0], ary, y0, plane_v, dfunc_v, dw_v,
                   signature.args[4])
        width = builder.extract_value(context.make_array(signature.args[0])(
            context, builder, value=ary).shape, 1)
        inner = _inner(builder, row, _xs(builder, row, x_v))
        lanes = _lane_range(builder, builder.extract_value(lanes_v, 0),
                            builder.extract_value(lanes_v, 1))
        first = _edge_lanes(builder, edges_v, 3)
        # The lanes outside lanes[0]..lanes[1] get -2**30 on the first edge: its values
        # stay below 2**28 in magnitude on the block (see setup.BLOCK_COLS), so those
        # lanes stay outside on every row, and the loop tests the edges alone (a mask
        # of its own made LLVM pack the lane masks to 16 bits and back: 9 instructions
        # a row where 3 do, and a scatter of small triangles 8 % slower).
        first[0] = builder.add(first[0], builder.select(
            lanes, ir.Constant(_VI, [0] * LANES), ir.Constant(_VI, [-(1 << 30)] * LANES)))
        steps = [_splat(builder, builder.trunc(builder.extract_value(edges_v, 3 * k + 2), _I32))
                 for k in range(3)]
        results = []
        with builder.if_else(row.write) as (writes, reads):
            for branch, write in ((writes, True), (reads, False)):
                with branch:
                    results.append((_rows_loop(builder, row, x_v, y0, y1, width, inner,
                                               first, steps, write), builder.block))
        return _phi(builder, _I64, results)

    return sig, codegen


def _rows_loop(builder: ir.IRBuilder, row: _Row, x: ir.Value, y0: ir.Value, y1: ir.Value,
               width: ir.Value, inner: ir.Value, first: list,
               steps: list, write: bool) -> ir.Value:
    """depth_rows' loop over rows y0..y1, storing the passing depths when ``write``;
    returns the count (int64), summed row by row as a popcount of the pass mask: a
    few rows a triangle, so the vector sum's reduction at the end cost more."""
    one = ir.Constant(_VF, [1.0] * LANES)
    entry = builder.block
    loop = builder.append_basic_block("rows.loop")
    body = builder.append_basic_block("rows.body")
    out = builder.append_basic_block("rows.out")
    builder.branch(loop)

    builder.position_at_end(loop)
    y = builder.phi(_I64)
    yf = builder.phi(_VF)
    acc = builder.phi(_I64)
    es = [builder.phi(_VI) for _ in range(3)]
    y.add_incoming(y0, entry)
    yf.add_incoming(row.y, entry)
    acc.add_incoming(ir.Constant(_I64, 0), entry)
    for e, e0 in zip(es, first, strict=True):
        e.add_incoming(e0, entry)
    builder.cbranch(builder.icmp_signed("<=", y, y1), body, out)

    builder.position_at_end(body)
    mask = _inside(builder, es)
    passed = _block(builder, row, builder.add(builder.mul(y, width), x), inner, yf, mask,
                    write)
    acc.add_incoming(builder.add(acc, _count(builder, passed)[0]), builder.block)
    y.add_incoming(builder.add(y, ir.Constant(_I64, 1)), builder.block)
    yf.add_incoming(builder.fadd(yf, one), builder.block)  # exact: row indices < 2**24
    for e, b in zip(es, steps, strict=True):
        e.add_incoming(builder.add(e, b), builder.block)
    builder.branch(loop)

    builder.position_at_end(out)
    return acc
