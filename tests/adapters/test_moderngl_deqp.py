"""The dEQP occlusion query matrix (es3fOcclusionQueryTests) on both backends.

Occluders: scissor, depth write, scissored depth clear, stencil write, scissored stencil
clear; every single one, pair, triple, quadruple and all five; for samples_passed,
any_samples_passed and any_samples_passed_conservative.  As in dEQP, the query result
must agree with what the framebuffer shows (target-colored pixels); here in addition the
two backends must agree with each other, and for recorded samples_passed queries the
per-pixel fragment image must match the target-colored pixels exactly.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import softocc

from .gl_support import make_gl, require_gl

W, H = 64, 48
OCCLUDERS = ("scissor", "depth_write", "depth_clear", "stencil_write", "stencil_clear")
COMBOS = [c for n in range(1, 6) for c in itertools.combinations(OCCLUDERS, n)]
ITERATIONS = 6
TARGET = (0.0, 1.0, 0.0, 1.0)  # green; occluders are drawn blue, background is black


def random_quads(rng: np.random.Generator, n: int, z: tuple[float, float]) -> tuple:
    """``n`` random triangles (3 vertices each) in NDC with depths in ``z``."""
    pos = np.concatenate([rng.uniform(-1.1, 1.1, (3 * n, 2)),
                          rng.uniform(z[0], z[1], (3 * n, 1))], axis=1)
    return pos.astype(np.float32), np.arange(3 * n, dtype=np.int32).reshape(n, 3)


def random_box(rng: np.random.Generator) -> tuple[int, int, int, int]:
    x, y = int(rng.integers(0, W - 8)), int(rng.integers(0, H - 8))
    return x, y, int(rng.integers(4, W - x + 1)), int(rng.integers(4, H - y + 1))


def case(ctx: softocc.BaseContext, occluders: tuple, target: str, seed: int) -> tuple:
    """One dEQP iteration; returns (result, target-colored mask, fragments or None)."""
    rng = np.random.default_rng(seed)
    ctx.scissor = None
    ctx.color_mask = (True, True, True, True)
    ctx.depth_mask = True
    ctx.stencil_mask(0xFF)
    ctx.clear(color=(0, 0, 0, 1), depth=1.0, stencil=0)
    ctx.depth_test = True
    ctx.depth_func = "<"
    ctx.stencil_test = False
    if "depth_write" in occluders:
        ctx.draw(ctx.mesh(*random_quads(rng, 3, (-0.5, 0.0))), color=(0, 0, 1, 1))
    if "depth_clear" in occluders:
        ctx.scissor = random_box(rng)
        ctx.clear(depth=0.0)
        ctx.scissor = None
    if "stencil_write" in occluders:
        ctx.stencil_test = True
        ctx.stencil_func("always", 1, 0xFF)
        ctx.stencil_op("keep", "keep", "replace")
        ctx.depth_mask = False
        ctx.color_mask = (False, False, False, False)
        ctx.draw(ctx.mesh(*random_quads(rng, 3, (-1.0, 1.0))))
        ctx.depth_mask = True
        ctx.color_mask = (True, True, True, True)
        ctx.stencil_test = False
    if "stencil_clear" in occluders:
        ctx.scissor = random_box(rng)
        ctx.clear(stencil=1)
        ctx.scissor = None
    if "stencil_write" in occluders or "stencil_clear" in occluders:
        ctx.stencil_test = True
        ctx.stencil_func("!=", 1, 0xFF)
        ctx.stencil_op("keep", "keep", "keep")
    if "scissor" in occluders:
        ctx.scissor = random_box(rng)
    q = ctx.query(target, record=target == "samples_passed")
    with q:
        ctx.draw(ctx.mesh(*random_quads(rng, 2, (-0.2, 0.8))), color=TARGET)
    ctx.scissor = None
    ctx.stencil_test = False
    shown = (ctx.read_color() == np.array([0, 255, 0, 255], np.uint8)).all(axis=2)
    return q.result, shown, (q.fragments if q.record else None)


@pytest.mark.parametrize("target", softocc.QUERY_TARGETS)
@pytest.mark.parametrize("occluders", COMBOS, ids=["+".join(c) for c in COMBOS])
def test_occlusion_query_matrix(occluders: tuple, target: str) -> None:
    """31 occluder combinations x 3 targets x ITERATIONS random scenes, both backends."""
    require_gl()
    soft = softocc.create_context(W, H)
    gl = make_gl(W, H)
    try:
        for it in range(ITERATIONS):
            seed = sum(ord(c) for c in "".join(occluders)) * 1000 + it
            runs = [case(ctx, occluders, target, seed) for ctx in (soft, gl)]
            for name, (result, shown, frags) in zip(("soft", "moderngl"), runs, strict=True):
                visible = int(shown.sum())
                where = f"{name} {'+'.join(occluders)} {target} iteration {it}"
                if target == "samples_passed":
                    # Triangles of the target may overlap: compare per pixel fragments.
                    assert frags.sum() == result, where
                    assert np.array_equal(frags > 0, shown), where
                    assert (result > 0) == (visible > 0), where
                elif target == "any_samples_passed":
                    assert result == (visible > 0), where
                else:  # conservative: may say True when nothing shows, never False if shown
                    assert result or visible == 0, where
            assert runs[0][0] == runs[1][0], f"backends differ: {occluders} {target} {it}"
            assert np.array_equal(runs[0][1], runs[1][1]), f"framebuffers differ: {occluders}"
    finally:
        gl.release()


def test_matrix_size() -> None:
    """Every single, pair, triple, quadruple and all five occluders: 31 combinations."""
    assert [sum(len(c) == n for c in COMBOS) for n in range(1, 6)] == [5, 10, 10, 5, 1]
