"""Bad input is a ValueError that says what is wrong, raised before anything runs."""

from __future__ import annotations

import re

import numpy as np
import pytest

import softocc
from tests.helpers import QUAD_TRIS, quad, quad_positions

GOOD_POS = quad_positions(0.0)[:, :3]


def ctx8() -> softocc.BaseContext:
    return softocc.create_context(8, 8)


# ---------------------------------------------------------------------------------------
# positions
@pytest.mark.parametrize("pos", [
    np.zeros((4,), np.float32),
    np.zeros((4, 2), np.float32),
    np.zeros((4, 5), np.float32),
    np.zeros((2, 4, 3), np.float32),
    np.float32(1.0),
])
def test_positions_wrong_shape(pos):
    with pytest.raises(ValueError, match=r"positions must have shape \(N, 3\) or \(N, 4\)"):
        ctx8().mesh(pos, QUAD_TRIS)


@pytest.mark.parametrize("pos", [
    np.ones((4, 3), bool),
    np.array([[1, 2, 3]] * 4, dtype=object),
    np.ones((4, 3), np.complex64),
    np.array([["a", "b", "c"]] * 4),
    np.array([[b"a", b"b", b"c"]] * 4),
])
def test_positions_non_numeric_dtype(pos):
    msg = "positions must be a numeric .* got dtype " + re.escape(str(pos.dtype))
    with pytest.raises(ValueError, match=msg):
        ctx8().mesh(pos, QUAD_TRIS)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_positions_nan_or_inf(bad):
    pos = GOOD_POS.copy()
    pos[2, 1] = bad
    with pytest.raises(ValueError, match=r"positions holds 1 NaN or infinite value"):
        ctx8().mesh(pos, QUAD_TRIS)


def test_positions_float64_overflowing_float32():
    pos = GOOD_POS.astype(np.float64)
    pos[0, 0] = 1e39
    pos[1, 2] = -4e38
    with pytest.raises(ValueError, match=r"positions holds 2 NaN or infinite .*float32"):
        ctx8().mesh(pos, QUAD_TRIS)


def test_positions_accepted_forms():
    ctx = ctx8()
    m = ctx.mesh(GOOD_POS.astype(np.float64).tolist(), QUAD_TRIS.tolist())
    assert m.positions.dtype == np.float32 and m.positions.shape == (4, 4)
    assert (m.positions[:, 3] == 1).all()  # w = 1 for (N, 3)
    m = ctx.mesh(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0]], np.int16), [[0, 1, 2]])
    assert m.positions.dtype == np.float32 and m.n_triangles == 1
    assert not m.positions.flags.writeable and not m.triangles.flags.writeable
    m = ctx.mesh(np.zeros((3, 4)), np.zeros((0, 3), np.int64))  # an empty mesh draws nothing
    q = ctx.query()
    with q:
        ctx.draw(m)
    assert q.result == 0


# ---------------------------------------------------------------------------------------
# triangles
@pytest.mark.parametrize("tris", [
    np.array([0, 1, 2]),
    np.array([[0, 1], [2, 3]]),
    np.array([[0, 1, 2, 3]]),
    np.zeros((1, 3, 1), int),
])
def test_triangles_wrong_shape(tris):
    with pytest.raises(ValueError, match=r"triangles must have shape \(M, 3\)"):
        ctx8().mesh(GOOD_POS, tris)


@pytest.mark.parametrize("tris", [
    np.array([[0.0, 1.0, 2.0]]),
    np.array([[True, False, True]]),
    np.array([["0", "1", "2"]]),
    np.array([[0, 1, 2]], dtype=object),
])
def test_triangles_non_integer_dtype(tris):
    with pytest.raises(ValueError, match="triangles must be an integer array, got dtype "
                       + re.escape(str(tris.dtype))):
        ctx8().mesh(GOOD_POS, tris)


@pytest.mark.parametrize("tris,rng", [([[0, 1, -1]], r"\[-1, 1\]"), ([[0, 4, 2]], r"\[0, 4\]"),
                                      ([[0, 1, 2], [3, 2, 9]], r"\[0, 9\]")])
def test_triangle_indices_out_of_range(tris, rng):
    msg = r"triangle indices must lie in \[0, 3\], got range " + rng
    with pytest.raises(ValueError, match=msg):
        ctx8().mesh(GOOD_POS, np.array(tris))


def test_triangles_unsigned_in_range_ok():
    m = ctx8().mesh(GOOD_POS, QUAD_TRIS.astype(np.uint8))
    assert m.triangles.dtype == np.int32


# ---------------------------------------------------------------------------------------
# draw arguments
@pytest.mark.parametrize("mvp", [np.eye(3), np.eye(4)[:3], np.zeros(16), np.eye(4)[None]])
def test_mvp_wrong_shape(mvp):
    ctx = ctx8()
    with pytest.raises(ValueError, match=r"mvp must have shape \(4, 4\)"):
        ctx.draw(quad(ctx), mvp=mvp)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_mvp_nan_or_inf(bad):
    ctx = ctx8()
    m = np.eye(4)
    m[1, 3] = bad
    with pytest.raises(ValueError, match="mvp holds 1 NaN or infinite"):
        ctx.draw(quad(ctx), mvp=m)


def test_mvp_non_numeric():
    ctx = ctx8()
    with pytest.raises(ValueError, match="mvp must be a numeric"):
        ctx.draw(quad(ctx), mvp=np.eye(4, dtype=bool))


@pytest.mark.parametrize("cols", [np.ones((3, 3)), np.ones((5, 4)), np.ones((4, 2)),
                                  np.ones((4, 5)), np.ones(4), np.ones((4, 4, 1))])
def test_colors_wrong_shape(cols):
    ctx = ctx8()
    with pytest.raises(ValueError, match=r"colors must have shape \(4, 3\|4\)"):
        ctx.draw(quad(ctx), colors=cols)


def test_colors_nan_and_dtype():
    ctx = ctx8()
    cols = np.ones((4, 4))
    cols[0, 0] = np.nan
    with pytest.raises(ValueError, match="colors holds 1 NaN"):
        ctx.draw(quad(ctx), colors=cols)
    with pytest.raises(ValueError, match="colors must be a numeric"):
        ctx.draw(quad(ctx), colors=np.ones((4, 4), bool))


@pytest.mark.parametrize("color", [(1, 1), (1, 1, 1, 1, 1), 1.0, [[1, 1, 1]]])
def test_flat_color_wrong_shape(color):
    ctx = ctx8()
    with pytest.raises(ValueError, match="color must be 3 or 4 numbers"):
        ctx.draw(quad(ctx), color=color)
    with pytest.raises(ValueError, match="clear color must be 3 or 4 numbers"):
        ctx.clear(color=color)


def test_flat_color_nan():
    ctx = ctx8()
    with pytest.raises(ValueError, match="color holds 1 NaN"):
        ctx.draw(quad(ctx), color=(1, np.nan, 1, 1))


@pytest.mark.parametrize("depth", [np.nan, np.inf, "0.5", True, None])
def test_clear_depth_invalid(depth):
    ctx = ctx8()
    if depth is None:
        ctx.clear(depth=None, stencil=1)  # None is simply "not this buffer"
        assert (ctx.read_depth() == 1).all()
        return
    with pytest.raises(ValueError, match="clear depth must be"):
        ctx.clear(depth=depth)


@pytest.mark.parametrize("stencil", [1.0, True, "1"])
def test_clear_stencil_invalid(stencil):
    with pytest.raises(ValueError, match="clear stencil must be an integer"):
        ctx8().clear(stencil=stencil)


@pytest.mark.parametrize("value", [-1, 0x1AB, 2**31 + 7, 2**64 + 5, -(2**63) - 1])
def test_clear_stencil_any_integer_is_masked_or_rejected_cleanly(value):
    """GL masks the clear value to the stencil bits; an integer too large to pass must be a
    ValueError, not a crash in the kernel (OverflowError)."""
    ctx = ctx8()
    try:
        ctx.clear(stencil=value)
    except ValueError:
        return
    assert (ctx.read_stencil() == value & 0xFF).all()


def test_draw_needs_a_mesh():
    ctx = ctx8()
    with pytest.raises(ValueError, match="draw needs a Mesh made by ctx.mesh"):
        ctx.draw(GOOD_POS)


def test_draw_mesh_of_another_context():
    a, b = ctx8(), ctx8()
    m = a.mesh(GOOD_POS, QUAD_TRIS, name="theirs")
    with pytest.raises(ValueError, match=r"Mesh\('theirs'.*belongs to another context"):
        b.draw(m)
    q = b.query()
    with q:
        with pytest.raises(ValueError):
            b.draw(m)
    assert q.result == 0 and (b.read_color() == 0).all()


def test_failed_draw_changes_nothing():
    ctx = ctx8()
    q = ctx.query()
    with q:
        with pytest.raises(ValueError):
            ctx.draw(quad(ctx), colors=np.ones((3, 4)))
    assert q.result == 0 and q.draws == 0 and (ctx.read_color() == 0).all()


# ---------------------------------------------------------------------------------------
# state enums
@pytest.mark.parametrize("func", ["lt", "=", "<>", "", None, 1])
def test_unknown_depth_func(func):
    ctx = ctx8()
    with pytest.raises(ValueError, match="depth func"):
        ctx.depth_func = func
    assert ctx.depth_func == "<"


@pytest.mark.parametrize("func", ["lt", "=", None, 7])
def test_unknown_stencil_func(func):
    with pytest.raises(ValueError, match="stencil func"):
        ctx8().stencil_func(func, 0)


@pytest.mark.parametrize("ops", [("keep", "keep", "inc"), ("wrap", "keep", "keep"),
                                 ("keep", None, "keep"), ("keep", "keep", 0)])
def test_unknown_stencil_op(ops):
    ctx = ctx8()
    with pytest.raises(ValueError, match="unknown stencil op"):
        ctx.stencil_op(*ops)
    assert ctx._state.front.dppass == "keep"  # nothing was changed


@pytest.mark.parametrize("call", [
    lambda c: c.stencil_func("always", 0, 0xFF, face="both"),
    lambda c: c.stencil_op("keep", "keep", "keep", face="FRONT_AND_BACK "),
    lambda c: c.stencil_mask(0xFF, face=None),
])
def test_unknown_face(call):
    with pytest.raises(ValueError, match="unknown face"):
        call(ctx8())


@pytest.mark.parametrize("value,what", [("1", "stencil ref"), (1.5, "stencil ref"),
                                        (True, "stencil ref")])
def test_stencil_ref_must_be_integer(value, what):
    with pytest.raises(ValueError, match=f"{what} must be an integer"):
        ctx8().stencil_func("always", value)


def test_stencil_masks_must_be_integers():
    with pytest.raises(ValueError, match="stencil mask must be an integer"):
        ctx8().stencil_func("always", 0, 0.5)
    with pytest.raises(ValueError, match="stencil write mask must be an integer"):
        ctx8().stencil_mask("ff")
    with pytest.raises(ValueError, match="stencil write mask must be an integer"):
        ctx8().stencil_write_mask = False


@pytest.mark.parametrize("value", ["none", "BACK", "both", False, 0, ["back"], {}])
def test_unknown_cull_face(value):
    ctx = ctx8()
    with pytest.raises(ValueError, match="unknown cull_face"):
        ctx.cull_face = value
    assert ctx.cull_face is None


@pytest.mark.parametrize("value", ["CCW ", "clockwise", None, 0, ["ccw"]])
def test_unknown_front_face(value):
    ctx = ctx8()
    with pytest.raises(ValueError, match="unknown front_face"):
        ctx.front_face = value
    assert ctx.front_face == "ccw"


@pytest.mark.parametrize("target", ["samples", "time_elapsed", "", None])
def test_unknown_query_target(target):
    with pytest.raises(ValueError, match="unknown query target"):
        ctx8().query(target)


@pytest.mark.parametrize("backend", ["gl", "Soft", "vulkan", ""])
def test_unknown_backend(backend):
    with pytest.raises(ValueError, match=f"unknown backend {backend!r}"):
        softocc.create_context(8, 8, backend=backend)


def test_soft_backend_takes_no_options():
    with pytest.raises(ValueError, match="soft backend takes no options"):
        softocc.create_context(8, 8, device=0)


@pytest.mark.parametrize("mask", [(True, True, True), (True,) * 5, ()])
def test_color_mask_wrong_length(mask):
    with pytest.raises(ValueError, match="color_mask must be 4 booleans"):
        ctx8().color_mask = mask


# ---------------------------------------------------------------------------------------
# viewport and scissor
@pytest.mark.parametrize("attr", ["viewport", "scissor"])
@pytest.mark.parametrize("rect,msg", [
    ((0, 0, 8), "must have 4 integers"),
    ((0, 0, 8, 8, 0), "must have 4 integers"),
    (5, r"must be \(x, y, w, h\)"),
    ((0.0, 0, 8, 8), "must hold integers"),
    ((0, 0, 8.5, 8), "must hold integers"),
    ((0, 0, True, 8), "must hold integers"),
    ((0, 0, "8", 8), "must hold integers"),
    ((0, 0, -1, 8), "width and height must be >= 0"),
    ((0, 0, 8, -3), "width and height must be >= 0"),
    ((0, 0, 10**6, 8), "out of range"),
])
def test_bad_rect(attr, rect, msg):
    ctx = ctx8()
    before = getattr(ctx, attr)
    with pytest.raises(ValueError, match=f"{attr} .*{msg}|{attr} {msg}"):
        setattr(ctx, attr, rect)
    assert getattr(ctx, attr) == before


def test_good_rects():
    ctx = ctx8()
    assert ctx.viewport == (0, 0, 8, 8) and ctx.scissor is None
    ctx.viewport = np.array([-3, 2, 0, 4])
    assert ctx.viewport == (-3, 2, 0, 4) and all(type(v) is int for v in ctx.viewport)
    ctx.scissor = [1, 1, 2, 2]
    assert ctx.scissor == (1, 1, 2, 2)
    ctx.scissor = None
    assert ctx.scissor is None


# ---------------------------------------------------------------------------------------
# framebuffer size
@pytest.mark.parametrize("w,h,msg", [
    (0, 8, r"width must lie in \[1, 16384\], got 0"),
    (8, 0, r"height must lie in \[1, 16384\], got 0"),
    (-4, 8, "width must lie in"),
    (8, 16385, r"height must lie in \[1, 16384\], got 16385"),
    (8.0, 8, "width must be an integer, got 8.0"),
    (8, 2.5, "height must be an integer"),
    (True, 8, "width must be an integer, got True"),
    (8, False, "height must be an integer, got False"),
    ("8", 8, "width must be an integer"),
    (None, 8, "width must be an integer"),
])
def test_bad_framebuffer_size(w, h, msg):
    with pytest.raises(ValueError, match="framebuffer " + msg):
        softocc.create_context(w, h)


def test_framebuffer_size_limits_ok():
    ctx = softocc.create_context(np.int64(1), 16384)
    assert ctx.size == (1, 16384) and type(ctx.width) is int
    assert ctx.read_depth().shape == (16384, 1)


# ---------------------------------------------------------------------------------------
# queries and conditional render argument checks
def test_conditional_render_needs_a_query():
    ctx = ctx8()
    with pytest.raises(ValueError, match="needs a query of this context"), \
            ctx.conditional_render("q"):
        pass
