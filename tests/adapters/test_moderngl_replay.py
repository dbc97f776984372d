"""The adapter's compiled batches: when a job needs the framebuffer restored, which GL
queries are issued, that both shortcuts keep the soft backend's results, and the shared
headless GL context."""

from __future__ import annotations

import gc

import numpy as np

import softocc
from softocc.adapters.moderngl.replay import live_slots, restore_needs

from .gl_support import make_gl, require_gl

TRI = np.array([[-1, -1, 0.5], [1, -1, 0.5], [-1, 1, 0.5]], dtype=np.float32)
QUAD = np.array([[-1, -1, 0.25], [1, -1, 0.25], [1, 1, 0.25], [-1, 1, 0.25]], dtype=np.float32)


def _mvps(J: int) -> np.ndarray:
    m = np.stack([np.diag([s, s, 1.0, 1.0]) for s in np.linspace(0.4, 1.2, J)])
    return m.astype(np.float32)


def _record(ctx: softocc.BaseContext, J: int, clear_first: bool,
            enabled: np.ndarray) -> tuple:
    """The per-vertex pattern (depth clear, occluder into depth, light counted) as one
    batch; without ``clear_first`` each job's occluder lands on the previous depth."""
    tri = ctx.mesh(TRI, [[0, 1, 2]], name="tri")
    quad = ctx.mesh(QUAD, [[0, 1, 2], [0, 2, 3]], name="quad")
    b = ctx.batch(J)
    b.color_mask = (False, False, False, False)
    b.depth_test = True
    if clear_first:
        b.clear(depth=1.0)
    b.draw(tri, mvp=_mvps(J), enabled=enabled)
    b.depth_mask = False
    q_empty = b.query()
    with q_empty:
        b.draw(quad, enabled=np.zeros(J, dtype=bool))
    q = b.query()
    with q:
        b.draw(quad)
    q_some = b.query()
    with q_some:
        b.draw(quad, enabled=enabled)
    return b, q, q_empty, q_some


def test_restore_needs_reads_the_command_list() -> None:
    """A batch whose jobs clear depth before using it needs no restore between jobs; one
    whose draws test depth before any clear does (a job must not see the last one's)."""
    ctx = softocc.create_context(8, 8)
    on = np.ones(4, dtype=bool)
    cleared, *_ = _record(ctx, 4, True, on)
    uncleared, *_ = _record(ctx, 4, False, on)
    assert restore_needs(cleared.commands) == (True, False)
    assert restore_needs(uncleared.commands) == (True, True)
    b = ctx.batch(2)
    b.color_mask = (False, False, False, False)
    b.depth_mask = False
    q = b.query()
    with q:
        b.draw(ctx.mesh(TRI, [[0, 1, 2]]))
    assert restore_needs(b.commands) == (False, False)  # nothing written at all
    b.color_mask = (True, False, False, False)
    b.draw(ctx.mesh(TRI, [[0, 1, 2]]))
    assert restore_needs(b.commands) == (True, True)  # a color draw is a partial write
    s = ctx.batch(2)
    s.scissor = (0, 0, 4, 4)
    s.clear(depth=0.5)  # a partial clear reads as "touched", not overwritten
    assert restore_needs(s.commands) == (True, True)


def test_live_slots_skip_queries_no_draw_reaches() -> None:
    """A query's GL query is issued only in the jobs that enable one of its draws."""
    ctx = softocc.create_context(8, 8)
    enabled = np.array([True, False, True, False, False])
    b, *_ = _record(ctx, 5, True, enabled)
    live = live_slots(b)
    assert live.shape == (5, 3)
    assert not live[:, 0].any()
    assert live[:, 1].all()
    assert np.array_equal(live[:, 2], enabled)


def test_compiled_batches_match_soft() -> None:
    """Both shortcuts (no restore between jobs that clear first; no GL query where no draw
    is enabled) and the restoring path give the soft backend's counts, and leave the
    context's depth buffer as it was."""
    require_gl()
    enabled = np.array([True, False, True, True, False, True])
    for clear_first in (True, False):
        out = []
        for ctx in (softocc.create_context(16, 16), make_gl(16, 16)):
            ctx.depth_test = True
            ctx.draw(ctx.mesh(QUAD * [1, 1, 2], [[0, 1, 2], [0, 2, 3]]))  # depth 0.75
            before = ctx.read_depth()
            b, q, q_empty, q_some = _record(ctx, len(enabled), clear_first, enabled)
            b.run()
            assert np.array_equal(ctx.read_depth(), before)
            out.append((q.result, q_empty.result, q_some.result))
            if ctx.backend == "moderngl":
                ctx.release()
        (soft, soft_empty, soft_some), (gl, gl_empty, gl_some) = out
        assert np.array_equal(soft, gl) and np.array_equal(soft_some, gl_some)
        assert np.array_equal(soft_empty, gl_empty) and not gl_empty.any()
        assert (gl_some[~enabled] == 0).all() and (gl_some[enabled] > 0).all()
        assert gl.min() > 0


def test_headless_contexts_share_one_gl_context_and_free_collected_objects() -> None:
    """create_context(backend="moderngl") reuses the thread's headless GL context, and a
    softocc context collected without release() has its GL objects freed by the next."""
    require_gl()
    from softocc.adapters.moderngl.programs import SHARED

    a = softocc.create_context(8, 8, backend="moderngl")
    b = softocc.create_context(8, 8, backend="moderngl")
    assert a._mgl is b._mgl
    shared = SHARED[a._mgl]
    b.mesh(TRI, [[0, 1, 2]])
    fbo = b._fbo
    del b
    gc.collect()
    assert len(shared.garbage) == 1
    a.clear(depth=1.0)  # the next command on the GL context frees them
    assert shared.garbage == []
    assert type(fbo.mglo).__name__ == "InvalidObject"  # moderngl's mark of a released object
    a.release()
