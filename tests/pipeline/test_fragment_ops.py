"""GL's per-fragment operations on the software backend, against hand-computed buffers and
numpy evaluations of GL's rules (depth, stencil, culling, color masks, clears, viewport)."""

from __future__ import annotations

import numpy as np
import pytest

import softocc
from tests.helpers import (
    FUNC_OPS,
    FUNCS,
    QUAD_TRIS,
    STENCIL_OPS,
    pixel_rect,
    quad,
    quad_positions,
    set_depth_columns,
    set_stencil,
    stencil_op_ref,
    unorm8_llvmpipe,
    window_depth,
)

W = H = 8


def ctx8(w: int = W, h: int = H) -> softocc.BaseContext:
    return softocc.create_context(w, h)


def count(ctx, mesh, **kw) -> int:
    q = ctx.query("samples_passed")
    with q:
        ctx.draw(mesh, **kw)
    return q.result


def halves_mesh(ctx):
    """Left half (columns 0-3) as two counter-clockwise triangles, right half (4-7) as two
    clockwise ones (window coordinates, y up)."""
    pos = np.array([[-1, -1, 0, 1], [0, -1, 0, 1], [0, 1, 0, 1], [-1, 1, 0, 1],
                    [1, -1, 0, 1], [1, 1, 0, 1]], dtype=np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3],   # ccw
                     [1, 5, 4], [1, 2, 5]],  # cw
                    dtype=np.int32)
    return ctx.mesh(pos, tris, name="halves")


LEFT = np.zeros((H, W), bool)
LEFT[:, :4] = True
RIGHT = ~LEFT


# ---------------------------------------------------------------------------------------
# depth
DEPTH_COLS = np.array([0.25, 0.5, 0.75, 0.5, 0.25, 1.0, 0.0, 0.5], dtype=np.float32)


@pytest.mark.parametrize("z_ndc", [-0.5, 0.0, 0.5])
@pytest.mark.parametrize("func", FUNCS)
def test_depth_func_against_known_buffer(func, z_ndc):
    ctx = ctx8()
    set_depth_columns(ctx, DEPTH_COLS)
    D = np.broadcast_to(DEPTH_COLS, (H, W)).copy()
    assert np.array_equal(ctx.read_depth(), D)
    ctx.depth_test = True
    ctx.depth_func = func
    z = window_depth(z_ndc)
    n = count(ctx, quad(ctx, z_ndc), color=(1, 0, 0, 1))
    passed = FUNC_OPS[func](z, D)
    assert n == int(passed.sum())
    np.testing.assert_array_equal(ctx.read_depth(), np.where(passed, z, D))
    np.testing.assert_array_equal(ctx.read_color()[..., 0], np.where(passed, 255, 0))


@pytest.mark.parametrize("alias,func", [("less", "<"), ("lequal", "<="), ("equal", "=="),
                                        ("greater", ">"), ("gequal", ">="),
                                        ("notequal", "!="), ("ALWAYS", "always"),
                                        ("Never", "never")])
def test_depth_func_aliases_behave_like_symbols(alias, func):
    results = []
    for f in (alias, func):
        ctx = ctx8()
        set_depth_columns(ctx, DEPTH_COLS)
        ctx.depth_test = True
        ctx.depth_func = f
        results.append((count(ctx, quad(ctx, 0.0)), ctx.read_depth()))
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])


def test_depth_mask_false_counts_but_does_not_write():
    ctx = ctx8()
    ctx.clear(depth=0.5)
    ctx.depth_test = True
    ctx.depth_func = "<"
    ctx.depth_mask = False
    assert count(ctx, quad(ctx, -0.5), color=(0, 1, 0, 1)) == 64
    assert (ctx.read_depth() == np.float32(0.5)).all()
    assert (ctx.read_color()[..., 1] == 255).all()  # color still written


def test_depth_test_disabled_passes_all_and_never_writes_depth():
    ctx = ctx8()
    ctx.clear(depth=0.5)
    ctx.depth_test = False
    ctx.depth_func = "never"  # ignored while the test is off
    ctx.depth_mask = True
    assert count(ctx, quad(ctx, 0.5), color=(0, 0, 1, 1)) == 64
    assert (ctx.read_depth() == np.float32(0.5)).all()
    assert (ctx.read_color()[..., 2] == 255).all()


def test_depth_less_second_draw_hidden_behind_first():
    ctx = ctx8()
    ctx.depth_test = True
    ctx.depth_func = "<"
    assert count(ctx, pixel_rect(ctx, 0, 0, 4, 8, z=-0.5)) == 32  # near, left half
    assert count(ctx, quad(ctx, 0.0)) == 32  # far quad only where the near one is not
    d = ctx.read_depth()
    assert (d[:, :4] == np.float32(0.25)).all() and (d[:, 4:] == np.float32(0.5)).all()


def test_depth_plane_is_interpolated_and_tested_per_pixel():
    """A quad whose depth goes from window 0 (left edge) to 1 (right edge): pixel centre x
    has window depth (x + 0.5) / 8; against a buffer of 0.5, '<' passes columns 0-3."""
    ctx = ctx8()
    ctx.clear(depth=0.5)
    ctx.depth_test = True
    pos = np.array([[-1, -1, -1, 1], [1, -1, 1, 1], [1, 1, 1, 1], [-1, 1, -1, 1]], np.float32)
    assert count(ctx, ctx.mesh(pos, QUAD_TRIS)) == 32
    d = ctx.read_depth()
    expected = (np.arange(4) + 0.5) / 8
    np.testing.assert_allclose(d[:, :4], np.broadcast_to(expected, (8, 4)), atol=1e-6)
    assert (d[:, 4:] == np.float32(0.5)).all()


# ---------------------------------------------------------------------------------------
# stencil operations
S_COLS = np.array([0, 1, 127, 128, 254, 255, 0x5A, 0xA5], dtype=np.uint8)
S_IMG = np.broadcast_to(S_COLS, (H, W)).copy()
REF = 0x3C


def _other(op: str) -> str:
    return "zero" if op == "invert" else "invert"


@pytest.mark.parametrize("path", ["sfail", "dpfail", "dppass"])
@pytest.mark.parametrize("op", STENCIL_OPS)
def test_stencil_op_on_each_path(op, path):
    ctx = ctx8()
    ctx.clear(depth=0.5)
    set_stencil(ctx, S_IMG)
    ctx.stencil_test = True
    ctx.depth_test = True
    other = _other(op)  # the other two paths would give a different image
    if path == "sfail":
        ctx.stencil_func("never", REF)
        ctx.depth_func = "always"
        ctx.stencil_op(op, other, other)
    elif path == "dpfail":
        ctx.stencil_func("always", REF)
        ctx.depth_func = "never"
        ctx.stencil_op(other, op, other)
    else:
        ctx.stencil_func("always", REF)
        ctx.depth_func = "always"
        ctx.stencil_op(other, other, op)
    n = count(ctx, quad(ctx, -0.5))
    np.testing.assert_array_equal(ctx.read_stencil(), stencil_op_ref(op, S_IMG, REF))
    assert n == (64 if path == "dppass" else 0)
    expected_depth = window_depth(-0.5) if path == "dppass" else np.float32(0.5)
    assert (ctx.read_depth() == expected_depth).all()


def test_stencil_saturation_and_wrap_values():
    """incr saturates at 255, decr at 0; the wrap variants wrap; invert flips all 8 bits."""
    got = {}
    for op in ("incr", "incr_wrap", "decr", "decr_wrap", "invert"):
        ctx = ctx8()
        set_stencil(ctx, S_IMG)
        ctx.stencil_test = True
        ctx.stencil_op("keep", "keep", op)
        ctx.draw(quad(ctx))
        got[op] = ctx.read_stencil()[0].tolist()
    assert got["incr"] == [1, 2, 128, 129, 255, 255, 0x5B, 0xA6]
    assert got["incr_wrap"] == [1, 2, 128, 129, 255, 0, 0x5B, 0xA6]
    assert got["decr"] == [0, 0, 126, 127, 253, 254, 0x59, 0xA4]
    assert got["decr_wrap"] == [255, 0, 126, 127, 253, 254, 0x59, 0xA4]
    assert got["invert"] == [255, 254, 128, 127, 1, 0, 0xA5, 0x5A]


def test_stencil_dppass_used_when_depth_test_disabled():
    ctx = ctx8()
    ctx.clear(depth=0.0)  # would fail any '<' test, but the depth test is off
    ctx.stencil_test = True
    ctx.depth_func = "never"
    ctx.stencil_op("zero", "zero", "incr")
    assert count(ctx, quad(ctx, 0.5)) == 64
    assert (ctx.read_stencil() == 1).all()


def test_stencil_untouched_when_stencil_test_disabled():
    ctx = ctx8()
    set_stencil(ctx, S_IMG)
    ctx.stencil_test = False
    ctx.stencil_func("never", 7)
    ctx.stencil_op("replace", "replace", "replace")
    assert count(ctx, quad(ctx)) == 64  # stencil func ignored too
    np.testing.assert_array_equal(ctx.read_stencil(), S_IMG)


@pytest.mark.parametrize("ref,stored", [(300, 255), (-7, 0), (255, 255), (0, 0)])
def test_stencil_replace_uses_ref_clamped_to_8_bits(ref, stored):
    ctx = ctx8()
    set_stencil(ctx, S_IMG)
    ctx.stencil_test = True
    ctx.stencil_func("always", ref)
    ctx.stencil_op("keep", "keep", "replace")
    ctx.draw(quad(ctx))
    assert (ctx.read_stencil() == stored).all()


# ---------------------------------------------------------------------------------------
# stencil functions
S_FUNC_IMG = ((np.arange(64) * 37 + 11) % 256).astype(np.uint8).reshape(H, W)
S_FUNC_IMG[0, :6] = [0x5A, 0x5F, 0xFF, 0x00, 0x40, 0x4A]
REF_MASKS = [(0x5A, 0xFF), (0x5A, 0x0F), (0x00, 0xF0), (0xFF, 0x81), (300, 0xFF),
             (-1, 0xFF), (0x40, 0x1C0), (0x13, 0x00)]


@pytest.mark.parametrize("ref,mask", REF_MASKS)
@pytest.mark.parametrize("func", FUNCS)
def test_stencil_func_matches_gl_rule(func, ref, mask):
    """Pass iff (ref & mask) FUNC (stencil & mask), ref clamped to [0, 255], mask to 8 bits;
    passing fragments get the dppass op, failing ones the sfail op."""
    ctx = ctx8()
    set_stencil(ctx, S_FUNC_IMG)
    ctx.stencil_test = True
    ctx.stencil_func(func, ref, mask)
    ctx.stencil_op("invert", "zero", "incr")
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(quad(ctx), color=(1, 1, 1, 1))
    m = mask & 0xFF
    r = min(max(ref, 0), 255)
    passed = FUNC_OPS[func](np.int64(r & m), S_FUNC_IMG.astype(np.int64) & m)
    assert q.result == int(passed.sum())
    np.testing.assert_array_equal(q.fragments, passed.astype(np.uint32))
    np.testing.assert_array_equal(ctx.read_color()[..., 0], np.where(passed, 255, 0))
    expected = np.where(passed, stencil_op_ref("incr", S_FUNC_IMG, r),
                        stencil_op_ref("invert", S_FUNC_IMG, r))
    np.testing.assert_array_equal(ctx.read_stencil(), expected)


def test_stencil_func_value_mask_hand_case():
    # ref 0x5A & 0x0F = 0xA; pixels with low nibble 0xA pass '=='.
    ctx = ctx8()
    set_stencil(ctx, S_FUNC_IMG)
    ctx.stencil_test = True
    ctx.stencil_func("==", 0x5A, 0x0F)
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx))
    row0 = q.fragments[0, :6].tolist()
    assert row0 == [1, 0, 0, 0, 0, 1]  # 0x5A, 0x5F, 0xFF, 0x00, 0x40, 0x4A


# ---------------------------------------------------------------------------------------
# stencil write masks
@pytest.mark.parametrize("wmask", [0x0F, 0xF0, 0x00, 0xFF, 0x1F0])
def test_stencil_write_mask_on_replace_and_invert(wmask):
    m = wmask & 0xFF
    for path, func in (("dppass", "always"), ("sfail", "never")):
        ctx = ctx8()
        set_stencil(ctx, S_IMG)
        ctx.stencil_test = True
        ctx.stencil_func(func, 0xAB)
        if path == "dppass":
            ctx.stencil_op("keep", "keep", "replace")
            new = np.full_like(S_IMG, 0xAB)
        else:
            ctx.stencil_op("invert", "keep", "keep")
            new = ~S_IMG
        ctx.stencil_write_mask = wmask
        n = count(ctx, quad(ctx))
        assert n == (64 if path == "dppass" else 0)
        expected = (S_IMG & ~np.uint8(m)) | (new & np.uint8(m))
        np.testing.assert_array_equal(ctx.read_stencil(), expected)


def test_stencil_write_mask_zero_still_counts():
    ctx = ctx8()
    ctx.stencil_test = True
    ctx.stencil_func("==", 0)
    ctx.stencil_op("incr", "incr", "incr")
    ctx.stencil_write_mask = 0
    assert count(ctx, quad(ctx)) == 64
    assert count(ctx, quad(ctx)) == 64  # nothing was written, so it passes again
    assert (ctx.read_stencil() == 0).all()


def test_stencil_write_mask_property_reads_front_mask():
    ctx = ctx8()
    ctx.stencil_mask(0x3C, face="front")
    ctx.stencil_mask(0xC3, face="back")
    assert ctx.stencil_write_mask == 0x3C
    ctx.stencil_write_mask = 0x11
    assert ctx.stencil_write_mask == 0x11


# ---------------------------------------------------------------------------------------
# separate front / back stencil state and facing
@pytest.mark.parametrize("front_face,front_region", [("ccw", LEFT), ("cw", RIGHT)])
def test_separate_stencil_ref_by_facing(front_face, front_region):
    ctx = ctx8()
    ctx.front_face = front_face
    ctx.stencil_test = True
    ctx.stencil_func("always", 1, face="front")
    ctx.stencil_func("always", 2, face="back")
    ctx.stencil_op("keep", "keep", "replace")
    assert count(ctx, halves_mesh(ctx)) == 64
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(front_region, 1, 2))


@pytest.mark.parametrize("front_face,front_region", [("ccw", LEFT), ("cw", RIGHT)])
def test_separate_stencil_ops_funcs_and_masks(front_face, front_region):
    ctx = ctx8()
    ctx.clear(stencil=10)
    ctx.front_face = front_face
    ctx.stencil_test = True
    ctx.stencil_op("keep", "keep", "incr", face="front")
    ctx.stencil_op("keep", "keep", "decr_wrap", face="back")
    ctx.draw(halves_mesh(ctx))
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(front_region, 11, 9))

    # funcs: front faces fail, back faces pass
    ctx.stencil_func("never", 0, face="front")
    ctx.stencil_func("always", 0, face="back")
    ctx.stencil_op("zero", "keep", "keep", face="front")
    ctx.stencil_op("keep", "keep", "invert", face="back")
    assert count(ctx, halves_mesh(ctx)) == 32
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(front_region, 0, 255 - 9))

    # write masks
    ctx.clear(stencil=0)
    ctx.stencil_func("always", 0xFF)
    ctx.stencil_op("keep", "keep", "replace")
    ctx.stencil_mask(0x0F, face="front")
    ctx.stencil_mask(0xF0, face="back")
    ctx.draw(halves_mesh(ctx))
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(front_region, 0x0F, 0xF0))


# ---------------------------------------------------------------------------------------
# culling
@pytest.mark.parametrize("front_face", ["ccw", "cw"])
@pytest.mark.parametrize("cull", [None, "back", "front", "front_and_back"])
def test_cull_face(cull, front_face):
    ctx = ctx8()
    ctx.front_face = front_face
    ctx.cull_face = cull
    front = LEFT if front_face == "ccw" else RIGHT
    drawn = {None: np.ones((H, W), bool), "back": front, "front": ~front,
             "front_and_back": np.zeros((H, W), bool)}[cull]
    ctx.stencil_test = True
    ctx.stencil_op("keep", "keep", "incr")
    assert count(ctx, halves_mesh(ctx)) == int(drawn.sum())
    np.testing.assert_array_equal(ctx.read_color()[..., 0], np.where(drawn, 255, 0))
    np.testing.assert_array_equal(ctx.read_stencil(), drawn.astype(np.uint8))


# ---------------------------------------------------------------------------------------
# colors
def test_color_mask_per_channel_flat():
    ctx = ctx8()
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8))
    assert ctx.read_color()[3, 5].tolist() == [51, 102, 153, 204]
    ctx.color_mask = (True, False, True, False)
    ctx.draw(quad(ctx), color=(1, 1, 1, 1))
    assert (ctx.read_color().reshape(-1, 4) == [255, 102, 255, 204]).all()
    ctx.color_mask = (False, True, False, False)
    ctx.draw(quad(ctx), color=(0, 0, 0, 0))
    assert (ctx.read_color().reshape(-1, 4) == [255, 0, 255, 204]).all()


def test_color_mask_all_off_writes_nothing_but_counts():
    ctx = ctx8()
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8))
    ctx.color_mask = (False, False, False, False)
    assert count(ctx, quad(ctx), color=(1, 1, 1, 1)) == 64
    assert (ctx.read_color().reshape(-1, 4) == [51, 102, 153, 204]).all()


def test_flat_rgb_color_gets_alpha_one():
    ctx = ctx8()
    ctx.draw(quad(ctx), color=(0, 1, 0))
    assert (ctx.read_color().reshape(-1, 4) == [0, 255, 0, 255]).all()


# w = 1 on the left corners and 2 on the right; red 0 on the left, 1 on the right.  The
# perspective-correct red at screen fraction s is s / (2 - s); at pixel centre column k,
# s = (2k + 1) / 16, so red * 255 = 255 (2k + 1) / (31 - 2k).  (Checked against llvmpipe.)
PERSPECTIVE_ROW = [8, 26, 47, 71, 100, 134, 174, 225]


def test_per_vertex_colors_are_perspective_correct_hand_values():
    ctx = ctx8()
    pos = quad_positions(0.0, w=[1.0, 2.0, 2.0, 1.0])
    cols = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0]], np.float32)
    ctx.draw(ctx.mesh(pos, QUAD_TRIS), colors=cols)
    img = ctx.read_color()
    for y in range(H):
        assert img[y, :, 0].tolist() == PERSPECTIVE_ROW
    assert (img[..., 1] == 0).all() and (img[..., 3] == 255).all()  # alpha 1 for RGB
    # Not the screen-linear value (s * 255 at column 4 would be 143).
    assert img[0, 4, 0] == 100


def _cross(u, v) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _perspective_reference(wv: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Float64 perspective-correct interpolation over a full-screen quad (QUAD_TRIS) on the
    8x8 framebuffer, evaluated at pixel centres; returns (H, W, 4) values in [0, 1]."""
    corners = np.array([[0, 0], [8, 0], [8, 8], [0, 8]], np.float64)
    out = np.empty((H, W, 4))
    for y in range(H):
        for x in range(W):
            p = np.array([x + 0.5, y + 0.5])
            tri = [0, 1, 2] if p[1] <= p[0] else [0, 2, 3]  # equal on the shared diagonal
            a, b, c = corners[tri]
            area = _cross(b - a, c - a)
            lam = np.array([_cross(c - b, p - b), _cross(a - c, p - c),
                            _cross(b - a, p - a)]) / area
            wt = lam / wv[tri]
            out[y, x] = (wt[:, None] * cols[tri]).sum(0) / wt.sum()
    return out


def test_per_vertex_colors_against_numpy_reference_with_color_mask():
    ctx = ctx8()
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8))
    wv = np.array([1.0, 2.0, 4.0, 1.5])
    cols = np.array([[1, 0, 0.25, 1], [0, 1, 0.5, 0], [0, 0, 1, 0.5], [1, 1, 0, 0.75]],
                    np.float32)
    ctx.color_mask = (True, False, True, True)
    ctx.draw(ctx.mesh(quad_positions(0.0, w=wv), QUAD_TRIS), colors=cols)
    img = ctx.read_color().astype(int)
    ref = _perspective_reference(wv, cols.astype(np.float64)) * 255
    assert (img[..., 1] == 102).all()  # green masked: the clear value stays
    for k in (0, 2, 3):
        want = np.floor(ref[..., k] + 0.5)
        assert np.abs(img[..., k] - want).max() <= 1
        clear_of_ties = np.abs(ref[..., k] - np.floor(ref[..., k]) - 0.5) > 1e-3
        np.testing.assert_array_equal(img[..., k][clear_of_ties], want[clear_of_ties])


@pytest.mark.parametrize("value,stored", [(0.5, 128), (0.0, 0), (1.0, 255), (-0.25, 0),
                                          (3.0, 255), (1 / 255, 1), (0.25, 64),
                                          (0.998, 254), (0.999, 255), (0.01, 3)])
def test_unorm8_conversion_of_flat_colors_and_clears(value, stored):
    ctx = ctx8()
    ctx.clear(color=(value, value, value, value))
    assert (ctx.read_color() == stored).all()
    ctx.clear()
    ctx.draw(quad(ctx), color=(value, value, value, value))
    assert (ctx.read_color() == stored).all()


# Values whose float32 product c * 255 is exactly k + 0.5 (the exact product is not):
# llvmpipe (Mesa 22.3.6, this environment) stores 0.3 -> 76, 0.9 -> 230, 0.1 -> 26,
# 0.7 -> 178, 2.5/255 -> 2; i.e. round-half-even of the float32 product c * 255.
TIE_VALUES = (0.3, 0.9, 0.1, 0.7, 2.5 / 255, 0.5, 0.65, 0.15)


def test_unorm8_ties_of_float32_product_round_half_even_like_llvmpipe():
    want = unorm8_llvmpipe(TIE_VALUES)
    assert want.tolist() == [76, 230, 26, 178, 2, 128, 166, 38]
    got_clear, got_draw = [], []
    for v in TIE_VALUES:
        ctx = ctx8(1, 1)
        ctx.clear(color=(v, v, v, v))
        got_clear.append(int(ctx.read_color()[0, 0, 0]))
        ctx.draw(quad(ctx), color=(v, v, v, v))
        got_draw.append(int(ctx.read_color()[0, 0, 0]))
    assert got_clear == want.tolist()
    assert got_draw == want.tolist()


# ---------------------------------------------------------------------------------------
# clears
def test_clear_defaults_and_selected_buffers():
    ctx = ctx8()
    ctx.clear(color=(1, 1, 1, 1), depth=0.25, stencil=9)
    ctx.clear(color=(0, 1, 0, 0))  # only color
    assert (ctx.read_depth() == np.float32(0.25)).all()
    assert (ctx.read_stencil() == 9).all()
    assert (ctx.read_color().reshape(-1, 4) == [0, 255, 0, 0]).all()
    ctx.clear(stencil=3)  # only stencil
    assert (ctx.read_stencil() == 3).all() and (ctx.read_depth() == np.float32(0.25)).all()
    ctx.clear()  # no argument: all three, to (0, 0, 0, 0), 1.0, 0
    assert (ctx.read_color() == 0).all()
    assert (ctx.read_depth() == 1.0).all()
    assert (ctx.read_stencil() == 0).all()


def test_initial_buffers():
    ctx = softocc.create_context(5, 3)
    assert ctx.read_color().shape == (3, 5, 4) and (ctx.read_color() == 0).all()
    assert ctx.read_depth().dtype == np.float32 and (ctx.read_depth() == 1.0).all()
    assert ctx.read_stencil().dtype == np.uint8 and (ctx.read_stencil() == 0).all()


@pytest.mark.parametrize("depth,stored", [(2.0, 1.0), (-1.0, 0.0), (0.3, np.float32(0.3))])
def test_clear_depth_is_clamped(depth, stored):
    ctx = ctx8()
    ctx.clear(depth=depth)
    assert (ctx.read_depth() == np.float32(stored)).all()


def test_clear_honours_scissor():
    ctx = ctx8()
    ctx.clear(color=(1, 0, 0, 1), depth=1.0, stencil=0)
    ctx.scissor = (2, 3, 3, 2)
    ctx.clear(color=(0, 1, 0, 1), depth=0.5, stencil=7)
    inside = np.zeros((H, W), bool)
    inside[3:5, 2:5] = True
    img = ctx.read_color()
    np.testing.assert_array_equal(img[..., 0], np.where(inside, 0, 255))
    np.testing.assert_array_equal(img[..., 1], np.where(inside, 255, 0))
    np.testing.assert_array_equal(ctx.read_depth(), np.where(inside, 0.5, 1.0).astype(np.float32))
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(inside, 7, 0))
    # a box partly outside the framebuffer clears the part inside
    ctx.scissor = (-2, 6, 4, 10)
    ctx.clear(stencil=1)
    part = np.zeros((H, W), bool)
    part[6:, :2] = True
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(part, 1, np.where(inside, 7, 0)))
    # an empty box clears nothing; turning the scissor off clears everything
    ctx.scissor = (0, 0, 0, 8)
    ctx.clear(stencil=200)
    assert (ctx.read_stencil() != 200).all()
    ctx.scissor = None
    ctx.clear(stencil=200)
    assert (ctx.read_stencil() == 200).all()


def test_clear_ignores_viewport():
    ctx = ctx8()
    ctx.viewport = (0, 0, 2, 2)
    ctx.clear(color=(1, 1, 1, 1), depth=0.0, stencil=5)
    assert (ctx.read_color() == 255).all() and (ctx.read_depth() == 0).all()
    assert (ctx.read_stencil() == 5).all()


def test_clear_honours_color_mask():
    ctx = ctx8()
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8))
    ctx.color_mask = (False, True, False, True)
    ctx.clear(color=(1, 1, 1, 1))
    assert (ctx.read_color().reshape(-1, 4) == [51, 255, 153, 255]).all()


def test_clear_honours_depth_mask_not_depth_test():
    ctx = ctx8()
    ctx.depth_mask = False
    ctx.clear(depth=0.25)
    assert (ctx.read_depth() == 1.0).all()
    ctx.clear()  # the default clear also leaves depth
    assert (ctx.read_depth() == 1.0).all()
    ctx.depth_mask = True
    ctx.depth_test = False  # clears write depth whatever the depth test
    ctx.clear(depth=0.25)
    assert (ctx.read_depth() == np.float32(0.25)).all()


def test_clear_honours_front_stencil_write_mask():
    ctx = ctx8()
    ctx.clear(stencil=0x50)
    ctx.stencil_mask(0x0F, face="front")
    ctx.stencil_mask(0xF0, face="back")  # glClear uses the front mask
    ctx.clear(stencil=0xAB)
    assert (ctx.read_stencil() == 0x5B).all()
    ctx.stencil_write_mask = 0
    ctx.clear(stencil=0xFF)
    assert (ctx.read_stencil() == 0x5B).all()
    ctx.stencil_write_mask = 0xFF
    ctx.clear(stencil=0x1FF)  # only the 8 stencil bits
    assert (ctx.read_stencil() == 0xFF).all()


# ---------------------------------------------------------------------------------------
# viewport and scissor on draws
def _region(x0, y0, x1, y1):
    r = np.zeros((H, W), bool)
    r[y0:y1, x0:x1] = True
    return r


@pytest.mark.parametrize("viewport,region", [
    ((2, 3, 4, 4), _region(2, 3, 6, 7)),
    ((-4, 0, 8, 8), _region(0, 0, 4, 8)),
    ((4, 4, 8, 8), _region(4, 4, 8, 8)),
    ((0, 0, 16, 2), _region(0, 0, 8, 2)),
    ((1, 1, 0, 5), _region(0, 0, 0, 0)),
])
def test_viewport_maps_full_screen_quad(viewport, region):
    ctx = ctx8()
    ctx.viewport = viewport
    assert ctx.viewport == viewport
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx))
    assert q.result == int(region.sum())
    np.testing.assert_array_equal(q.fragments, region.astype(np.uint32))
    np.testing.assert_array_equal(ctx.read_color()[..., 0], np.where(region, 255, 0))


def test_viewport_scales_ndc():
    ctx = ctx8()
    ctx.viewport = (2, 0, 4, 4)  # NDC [0, 1]^2 -> window x 4..6, y 2..4
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx, x0=0, y0=0, x1=1, y1=1))
    np.testing.assert_array_equal(q.fragments, _region(4, 2, 6, 4).astype(np.uint32))


def test_viewport_maps_depth_independently_of_xy():
    ctx = ctx8()
    ctx.viewport = (4, 0, 4, 8)
    ctx.depth_test = True
    ctx.depth_func = "always"
    ctx.draw(quad(ctx, 0.5))
    d = ctx.read_depth()
    assert (d[:, 4:] == np.float32(0.75)).all() and (d[:, :4] == 1.0).all()


def test_scissor_bounds_draws():
    ctx = ctx8()
    ctx.scissor = (1, 2, 3, 4)
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx))
    assert q.result == 12
    np.testing.assert_array_equal(q.fragments, _region(1, 2, 4, 6).astype(np.uint32))
    ctx.scissor = (6, 6, 10, 10)
    assert count(ctx, quad(ctx)) == 4
    ctx.scissor = (0, 0, 0, 0)
    assert count(ctx, quad(ctx)) == 0


def test_full_screen_quad_covers_each_pixel_once():
    ctx = softocc.create_context(16, 12)
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx))
    assert q.result == 16 * 12
    assert (q.fragments == 1).all()


# ---------------------------------------------------------------------------------------
# the occlusion counter and GL's order of operations
def test_counter_ignores_all_write_masks():
    ctx = ctx8()
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8), depth=0.5, stencil=4)
    ctx.scissor = (0, 0, 8, 4)
    ctx.clear(depth=0.0)  # bottom half: nothing passes '<'
    ctx.scissor = None
    ctx.depth_test = True
    ctx.stencil_test = True
    ctx.stencil_func("==", 4)
    ctx.stencil_op("zero", "zero", "zero")
    ctx.color_mask = (False, False, False, False)
    ctx.depth_mask = False
    ctx.stencil_write_mask = 0
    before = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    for target, want in (("samples_passed", 32), ("any_samples_passed", True),
                         ("any_samples_passed_conservative", True)):
        q = ctx.query(target)
        with q:
            ctx.draw(quad(ctx, -0.5))
        assert q.result == want
    for a, b in zip(before, (ctx.read_color(), ctx.read_depth(), ctx.read_stencil()),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_stencil_fail_does_not_write_depth_or_color():
    ctx = ctx8()
    ctx.clear(depth=0.5)
    ctx.depth_test = True
    ctx.depth_func = "always"
    ctx.stencil_test = True
    ctx.stencil_func("never", 0)
    assert count(ctx, quad(ctx, -0.5), color=(1, 1, 1, 1)) == 0
    assert (ctx.read_depth() == np.float32(0.5)).all()
    assert (ctx.read_color() == 0).all()


def test_depth_fail_does_not_write_depth_but_runs_dpfail():
    ctx = ctx8()
    ctx.clear(depth=0.25)
    ctx.depth_test = True
    ctx.depth_func = "<"
    ctx.stencil_test = True
    ctx.stencil_op("keep", "incr", "replace")
    ctx.stencil_func("always", 9)
    assert count(ctx, quad(ctx, 0.0)) == 0
    assert (ctx.read_depth() == np.float32(0.25)).all()
    assert (ctx.read_stencil() == 1).all()


def test_mixed_stencil_and_depth_outcomes_per_pixel():
    """Columns: stencil passes on even columns; depth passes on the left half.  Each
    pixel takes exactly one of sfail / dpfail / dppass, and only dppass writes depth."""
    ctx = ctx8()
    set_depth_columns(ctx, [0.75] * 4 + [0.25] * 4)
    set_stencil(ctx, np.broadcast_to(np.array([1, 0] * 4, np.uint8), (H, W)))
    ctx.depth_test = True
    ctx.stencil_test = True
    ctx.stencil_func("==", 1)
    ctx.stencil_op("replace", "incr", "invert")  # ref 1: sfail -> 1, dpfail 1 -> 2, dppass -> 254
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx, 0.0))  # window depth 0.5
    assert q.result == 16
    row_s = ctx.read_stencil()[0].tolist()
    assert row_s == [254, 1, 254, 1, 2, 1, 2, 1]
    row_d = ctx.read_depth()[0].tolist()
    assert row_d == [0.5, 0.75, 0.5, 0.75, 0.25, 0.25, 0.25, 0.25]
    assert q.fragments[0].tolist() == [1, 0, 1, 0, 0, 0, 0, 0]


# ---------------------------------------------------------------------------------------
# triangles of one draw run in order, one fragment at a time
def _rects_mesh(ctx, rects, zs, W_, H_):
    """One mesh of pixel-aligned rectangles (x, y, w, h) at NDC depths ``zs``, in order."""
    pos, tris = [], []
    for i, ((x, y, w, h), z) in enumerate(zip(rects, zs, strict=True)):
        pos.append(quad_positions(z, x0=2 * x / W_ - 1, x1=2 * (x + w) / W_ - 1,
                                  y0=2 * y / H_ - 1, y1=2 * (y + h) / H_ - 1))
        tris.append(QUAD_TRIS + 4 * i)
    return ctx.mesh(np.concatenate(pos), np.concatenate(tris), name="rects")


def test_overlapping_triangles_in_one_draw_apply_in_order():
    """A front-facing quad then a back-facing one over it, in one draw: the front face
    writes ref 5, then the back face's '== 5' test sees it and increments (reversed order
    would zero the stencil instead)."""
    ctx = ctx8()
    pos = np.concatenate([quad_positions(0.0), quad_positions(0.0, x0=-1, x1=0)])
    tris = np.concatenate([QUAD_TRIS, QUAD_TRIS[:, ::-1] + 4])  # second quad clockwise
    mesh = ctx.mesh(pos, tris)
    cols = np.array([[1, 0, 0, 1]] * 4 + [[0, 1, 0, 1]] * 4, np.float32)
    ctx.stencil_test = True
    ctx.stencil_func("always", 5, face="front")
    ctx.stencil_op("keep", "keep", "replace", face="front")
    ctx.stencil_func("==", 5, face="back")
    ctx.stencil_op("zero", "keep", "incr", face="back")
    q = ctx.query(record=True)
    with q:
        ctx.draw(mesh, colors=cols)
    assert q.result == 64 + 32
    np.testing.assert_array_equal(q.fragments, np.where(LEFT, 2, 1))
    np.testing.assert_array_equal(ctx.read_stencil(), np.where(LEFT, 6, 5))
    np.testing.assert_array_equal(ctx.read_color()[..., 1], np.where(LEFT, 255, 0))  # last wins


def test_thousands_of_triangles_in_one_draw_match_sequential_reference():
    """3000 triangles (1500 pixel rectangles at random depths) in one draw: the count, depth
    and last-written colors equal a numpy simulation of GL drawing them one by one."""
    rng = np.random.default_rng(11)
    W_, H_ = 32, 24
    n = 1500
    xs, ys = rng.integers(0, W_, n), rng.integers(0, H_, n)
    rects = [(int(x), int(y), int(rng.integers(1, W_ - x + 1)), int(rng.integers(1, H_ - y + 1)))
             for x, y in zip(xs, ys, strict=True)]
    zs = rng.integers(-64, 64, n) / 64.0  # exact in float32
    ctx = softocc.create_context(W_, H_)
    mesh = _rects_mesh(ctx, rects, zs, W_, H_)
    idx = np.arange(1, n + 1)
    cols = np.repeat(np.c_[idx % 256, idx // 256, np.zeros(n), np.full(n, 255)] / 255.0, 4, 0)
    ctx.depth_test = True
    ctx.depth_func = "<="
    ctx.stencil_test = True
    ctx.stencil_op("keep", "decr_wrap", "incr_wrap")
    q = ctx.query(record=True)
    with q:
        ctx.draw(mesh, colors=cols)

    D = np.ones((H_, W_), np.float32)
    S = np.zeros((H_, W_), np.int64)
    C = np.zeros((H_, W_), np.int64)
    R = np.zeros((H_, W_), np.int64)
    total = 0
    for i, ((x, y, w, h), z) in enumerate(zip(rects, zs, strict=True)):
        sl = np.s_[y:y + h, x:x + w]
        zw = window_depth(z)
        ok = zw <= D[sl]
        total += int(ok.sum())
        D[sl] = np.where(ok, zw, D[sl])
        S[sl] = np.where(ok, S[sl] + 1, S[sl] - 1) % 256
        C[sl] = np.where(ok, i + 1, C[sl])
        R[sl] += ok
    assert q.result == total
    np.testing.assert_array_equal(q.fragments, R)
    np.testing.assert_array_equal(ctx.read_depth(), D)
    np.testing.assert_array_equal(ctx.read_stencil(), S)
    img = ctx.read_color().astype(np.int64)
    np.testing.assert_array_equal(img[..., 0] + 256 * img[..., 1], C)


def test_clipped_triangles_cover_the_visible_part():
    """A quad far larger than the clip volume (clipped to a many-sided polygon, drawn as a
    fan) still covers every pixel exactly once; one crossing the near plane covers the part
    in front of the eye."""
    ctx = ctx8()
    big = quad(ctx, 0.0, x0=-40, x1=35, y0=-33, y1=50)
    q = ctx.query(record=True)
    with q:
        ctx.draw(big)
    assert q.result == 64 and (q.fragments == 1).all()
    # NDC z from -2 (left) to +1 (right) at w = 1, z = 1.5 x - 0.5: only z >= -1, i.e.
    # x >= -1/3 (window x >= 8/3), is inside the clip volume: pixel columns 3-7.
    pos = np.array([[-1, -1, -2, 1], [1, -1, 1, 1], [1, 1, 1, 1], [-1, 1, -2, 1]], np.float32)
    ctx.depth_test = True
    ctx.depth_func = "always"
    q = ctx.query(record=True)
    with q:
        ctx.draw(ctx.mesh(pos, QUAD_TRIS))
    want = np.zeros((H, W), np.uint32)
    want[:, 3:] = 1
    np.testing.assert_array_equal(q.fragments, want)
    xc = (np.arange(3, 8) + 0.5) / 4 - 1
    np.testing.assert_allclose(ctx.read_depth()[:, 3:], np.broadcast_to((1.5 * xc + 0.5) / 2,
                                                                         (H, 5)), atol=1e-6)
    assert (ctx.read_depth()[:, :3] == 1).all()


# ---------------------------------------------------------------------------------------
# coverage rules
def test_fill_rule_left_and_bottom_edges_own_pixel_centres():
    """A square from window (0.5, 0.5) to (2.5, 2.5): centres on its left and bottom edges
    are inside, those on its right and top edges are not (as llvmpipe does)."""
    ctx = ctx8()
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx, x0=-0.875, y0=-0.875, x1=-0.375, y1=-0.375))
    want = np.zeros((H, W), np.uint32)
    want[0:2, 0:2] = 1
    np.testing.assert_array_equal(q.fragments, want)


def test_degenerate_and_tiny_triangles_make_no_fragments():
    ctx = ctx8()
    pos = np.array([[-1, -1, 0], [0, 0, 0], [1, 1, 0],  # collinear
                    [-0.85, -0.95, 0], [-0.775, -0.95, 0], [-0.775, -0.775, 0],  # no centre
                    [0.1, 0.1, 0], [0.1, 0.1, 0], [0.6, 0.3, 0]], np.float32)  # repeated
    q = ctx.query()
    with q:
        ctx.draw(ctx.mesh(pos, [[0, 1, 2], [3, 4, 5], [6, 7, 8]]))
    assert q.result == 0


def test_vertices_behind_the_eye_are_clipped_not_projected():
    """clip = -(ndc, 1): the same NDC after the divide, but w < 0 puts every vertex outside
    the clip volume (-w <= x <= w is empty), so GL draws nothing."""
    ctx = ctx8()
    q = ctx.query()
    with q:
        ctx.draw(ctx.mesh(-quad_positions(0.0), QUAD_TRIS))
    assert q.result == 0
