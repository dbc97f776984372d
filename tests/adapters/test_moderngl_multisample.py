"""Multisampling on llvmpipe: the software backend's 4x framebuffer against Mesa's.

The differential suite of test_moderngl_parity.py, at 4 samples per pixel: the same seeded
random streams on both backends with ``samples=4``, every query result, recorded image,
draw count, resolved color buffer and sample-0 stencil and depth buffer compared.  One
known llvmpipe difference is worked around: its scissor test is wrong on multisampled
draws (``test_llvmpipe_multisample_scissor_bug`` names and shows it), so on llvmpipe the
scissor of a multisampled *draw* is applied in the fragment shader (a discard at
gl_FragCoord, GL's per-pixel rule) instead of by GL's scissor test; clears keep GL's.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

import softocc
from softocc.pipeline.state import S_SC, S_SCISSOR_ON

from . import test_moderngl_parity as parity
from .gl_support import renderer, require_gl

N_STREAMS = int(os.environ.get("SOFTOCC_MS_STREAMS", "150"))
SAMPLES = 4


def shader_scissor_context(width: int, height: int, samples: int = SAMPLES,
                           log_queries: bool = False) -> Any:
    """A moderngl context whose draws apply the scissor box in the fragment shader (a
    discard outside it, per pixel, as GL's scissor test is defined), with GL's scissor
    test off for draws only: llvmpipe's own is wrong on multisampled draws."""
    from softocc.adapters.moderngl import ModernGLContext

    class ShaderScissor(ModernGLContext):
        def _program(self, mvp: bool, vcol: bool, weighted: bool) -> Any:
            from softocc.adapters.moderngl import programs

            key = ("shader_scissor", mvp, vcol, weighted)
            prog = self._shared.programs.get(key)
            if prog is None:
                saved = programs.FRAGMENT_SHADER
                try:
                    import softocc.adapters.moderngl.context as mctx

                    mctx.FRAGMENT_SHADER = saved.replace(
                        "void main() {{",
                        "uniform vec4 sc_box;\nvoid main() {{\n    if (gl_FragCoord.x < sc_box.x"
                        " || gl_FragCoord.y < sc_box.y || gl_FragCoord.x >= sc_box.z"
                        " || gl_FragCoord.y >= sc_box.w) discard;")
                    real = self._shared.programs.pop((mvp, vcol, weighted), None)
                    prog = ModernGLContext._program(self, mvp, vcol, weighted)
                    self._shared.programs.pop((mvp, vcol, weighted))
                    if real is not None:
                        self._shared.programs[(mvp, vcol, weighted)] = real
                    self._shared.programs[key] = prog
                    # No scissor until a draw sets one: batches are compiled into GL calls
                    # that never pass through _draw below.
                    prog.prog["sc_box"].value = (-1e9, -1e9, 1e9, 1e9)
                finally:
                    mctx.FRAGMENT_SHADER = saved
            return prog

        def _draw(self, mesh: Any, mvp: Any, rgba: Any, vcol: Any, packed: Any) -> None:
            box = (-1e9, -1e9, 1e9, 1e9)
            if packed[S_SCISSOR_ON]:
                x, y, w, h = (int(v) for v in packed[S_SC:S_SC + 4])
                box = (x, y, x + w, y + h)
                packed = packed.copy()
                packed[S_SCISSOR_ON] = 0
            if mesh.n_triangles:
                _, prog = self._vao(mesh, mvp is not None, vcol)
                prog.prog["sc_box"].value = tuple(float(v) for v in box)
            super()._draw(mesh, mvp, rgba, vcol, packed)

    return ShaderScissor(width, height, gl_context=require_gl(), samples=samples,
                         log_queries=log_queries)


def run_both(s: parity.Stream, upto: int | None = None) -> tuple[dict, dict]:
    soft = softocc.create_context(s.width, s.height, samples=SAMPLES)
    gl = shader_scissor_context(s.width, s.height)
    try:
        return parity.play(soft, s, upto), parity.play(gl, s, upto)
    finally:
        gl.release()


def first_divergence(s: parity.Stream) -> tuple[int, Any, dict]:
    lo, hi = 0, len(s.ops)
    while lo < hi:
        mid = (lo + hi) // 2
        if parity.is_exact(parity.compare(*run_both(s, mid + 1))):
            lo = mid + 1
        else:
            hi = mid
    d = parity.compare(*run_both(s, lo + 1)) if lo < len(s.ops) else {}
    return lo, s.ops[lo] if lo < len(s.ops) else None, d


def test_multisample_streams_identical() -> None:
    """N random streams at 4x on both backends: every query result, recorded image, draw
    count, the resolved color buffer, sample 0's stencil and depth identical."""
    require_gl()
    totals = {"streams": 0, "query_results": 0, "nonzero_results": 0, "color_px": 0,
              "stencil_px": 0, "depth_px": 0, "depth_max": 0.0, "pixels": 0}
    bad = []
    for seed in range(N_STREAMS):
        s = parity.gen_stream(seed)
        a, b = run_both(s)
        d = parity.compare(a, b)
        totals["streams"] += 1
        totals["query_results"] += len(a["results"])
        totals["nonzero_results"] += sum(1 for r in a["results"] if r)
        for k in ("color_px", "stencil_px", "depth_px"):
            totals[k] += d[k]
        totals["pixels"] += s.width * s.height
        totals["depth_max"] = max(totals["depth_max"], d["depth_max"])
        if not parity.is_exact(d):
            bad.append((seed, d, sorted(s.features)))
    print(f"\nrenderer: {renderer()}\n4x streams: {totals}")
    if bad:
        lines = []
        for seed, d, feats in bad[:3]:
            at, op, dd = first_divergence(parity.gen_stream(seed))
            lines.append(f"seed {seed} {feats}: {d}\n    first divergence at op {at}: "
                         f"{parity._short(op)} -> {dd}")
        pytest.fail(f"{len(bad)} of {N_STREAMS} streams differ; totals {totals}\n"
                    + "\n".join(lines))


def test_multisample_batch_streams_identical() -> None:
    """Random streams recorded as batches of 1..5 jobs at 4x (per-job mvp and enabled):
    per-job results, recorded images and query logs identical on both backends, and the
    framebuffer the jobs start from is left as it was."""
    require_gl()
    # A compiled batch issues GL's own scissor test (it never calls the per-draw hook
    # that moves the scissor into the shader), which llvmpipe gets wrong at 4x
    # (test_llvmpipe_multisample_scissor_bug): batches with a scissor are compared in the
    # single-sample suite and, draw by draw, in test_multisample_streams_identical.
    seeds = [seed for seed in range(max(1, N_STREAMS // 6))
             if "scissor" not in parity.gen_stream(seed).features]
    assert len(seeds) > N_STREAMS // 12
    bad, n_results = parity.batch_streams(
        seeds,
        lambda w, h: softocc.create_context(w, h, log_queries=True, samples=SAMPLES),
        lambda w, h: shader_scissor_context(w, h, log_queries=True))
    print(f"\n4x batch streams: {len(seeds)}, per-job query results: {n_results}")
    assert not bad, f"{len(bad)} batch streams differ: {bad[:5]}"


def test_multisample_weighted_and_recorded_queries_match_llvmpipe() -> None:
    """A weighted query at 4x sums each passing sample's pixel weight divided by 4 (the
    adapter: additive blending per sample, resolved to the mean), and a recording query
    gives each pixel's passing samples: equal on both backends, and to the hand count of
    a rectangle from x = 0 to 1.5 (column 0: 4 samples, column 1: samples 0 and 2)."""
    from .gl_support import make_gl

    w = h = 8
    weights = np.arange(w * h, dtype=np.float32).reshape(h, w)
    out = {}
    for name, ctx in (("soft", softocc.create_context(w, h, samples=4)),
                      ("gl", make_gl(w, h, samples=4))):
        m = ctx.mesh([[-1, -1, 0.5], [1.5 / 4 - 1, -1, 0.5], [1.5 / 4 - 1, 1, 0.5],
                      [-1, 1, 0.5]], [[0, 1, 2], [0, 2, 3]])
        qw = ctx.query(weights=weights)
        with qw:
            ctx.draw(m)
        qr = ctx.query(record=True)
        with qr:
            ctx.draw(m)
        b = ctx.batch(2)
        bq = b.query(weights=weights)
        with bq:
            b.draw(m)
        out[name] = (qw.result, qw.weighted, qr.fragments, bq.result, bq.weighted)
        if name == "gl":
            ctx.release()
    want_w = float((weights[:, 0] * 4 + weights[:, 1] * 2).sum() / 4)
    for name in out:
        count, weighted, frags, bcount, bweighted = out[name]
        assert count == 48 and weighted == want_w, name
        assert frags[:, :2].tolist() == [[4, 2]] * h and frags[:, 2:].sum() == 0
        assert bcount.tolist() == [48, 48] and bweighted.tolist() == [want_w, want_w]


# ---- llvmpipe's facts, measured with raw GL on the shared context ---------------------

def _raw_gl() -> tuple[Any, Any]:
    """(moderngl context, PyOpenGL GL) for raw GL on the shared context; the adapter
    contexts rebind all their state at their next command (see _release_raw)."""
    mgl = require_gl()
    from OpenGL import GL

    mgl.mglo.__enter__()
    return mgl, GL


def _release_raw(mgl: Any) -> None:
    from softocc.adapters.moderngl.programs import SHARED

    shared = SHARED.get(mgl)
    if shared is not None:
        shared.user = None  # the next adapter command binds its framebuffer and state


def _ms_target(GL: Any, w: int, h: int, depth_texture: bool = False) -> tuple[int, int]:
    """A 4x framebuffer, RGBA8 + DEPTH32F_STENCIL8 (renderbuffer or multisample texture);
    returns (framebuffer, depth-stencil texture or 0)."""
    fb = int(GL.glGenFramebuffers(1))
    GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fb)
    rb = int(GL.glGenRenderbuffers(1))
    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
    GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, 4, GL.GL_RGBA8, w, h)
    GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                 GL.GL_RENDERBUFFER, rb)
    tex = 0
    if depth_texture:
        tex = int(GL.glGenTextures(1))
        GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, tex)
        GL.glTexImage2DMultisample(GL.GL_TEXTURE_2D_MULTISAMPLE, 4, GL.GL_DEPTH32F_STENCIL8,
                                   w, h, GL.GL_TRUE)
        GL.glFramebufferTexture2D(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT,
                                  GL.GL_TEXTURE_2D_MULTISAMPLE, tex, 0)
    else:
        ds = int(GL.glGenRenderbuffers(1))
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, ds)
        GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, 4, GL.GL_DEPTH32F_STENCIL8,
                                            w, h)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT,
                                     GL.GL_RENDERBUFFER, ds)
    assert GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER) == GL.GL_FRAMEBUFFER_COMPLETE
    return fb, tex


def _is_llvmpipe() -> bool:
    return "llvmpipe" in renderer()


def test_llvmpipe_sample_counts_and_positions() -> None:
    """llvmpipe's 4x positions are softocc's; it has no other count (1-3 give 4, more is
    an error), so the adapter refuses samples=2 there."""
    mgl, GL = _raw_gl()
    try:
        if not _is_llvmpipe():
            pytest.skip(f"llvmpipe's facts, not {renderer()}'s")
        import ctypes

        fb, _ = _ms_target(GL, 4, 4)
        pos = []
        for i in range(4):
            v = (ctypes.c_float * 2)()
            GL.glGetMultisamplefv(GL.GL_SAMPLE_POSITION, i, v)
            pos.append(list(v))
        assert pos == softocc.sample_positions(4).tolist()
        assert int(GL.glGetIntegerv(GL.GL_MAX_SAMPLES)) == 4
        GL.glDeleteFramebuffers(1, [fb])
    finally:
        _release_raw(mgl)
    from .gl_support import make_gl

    with pytest.raises(ValueError, match="gives 4 samples where 2"):
        make_gl(4, 4, samples=2)


def test_llvmpipe_multisample_scissor_bug() -> None:
    """llvmpipe's scissor test is wrong on multisampled draws: an 8 x 8 box passes 64, 72,
    72, 81 samples for sample indices 0..3 (the samples right of or above the pixel
    centre get one more column or row), where GL's per-pixel rule passes 64 each, as the
    software backend does (and the shader scissor the differential suite uses)."""
    from .gl_support import make_gl

    gl = make_gl(16, 16, samples=4)
    soft = softocc.create_context(16, 16, samples=4)
    shader = shader_scissor_context(16, 16)
    try:
        per_ctx = {}
        for name, ctx in (("gl", gl), ("soft", soft), ("shader", shader)):
            quad = ctx.mesh([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]],
                            [[0, 1, 2], [0, 2, 3]])
            ctx.scissor = (4, 4, 8, 8)
            ctx.stencil_test = True
            ctx.stencil_op("keep", "keep", "incr")
            q = ctx.query()
            with q:
                ctx.draw(quad)
            per_ctx[name] = q.result
        assert per_ctx["soft"] == per_ctx["shader"] == 256
        _, stencil, _ = soft.read_samples()
        assert [int(stencil[s].sum()) for s in range(4)] == [64, 64, 64, 64]
        if _is_llvmpipe():
            assert per_ctx["gl"] == 289
            # Per sample index, with GL's sample mask.
            GL = gl._GL
            counts = []
            quad = gl.mesh([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]],
                           [[0, 1, 2], [0, 2, 3]])
            for s in range(4):
                q = gl.query()
                gl._enter()
                GL.glEnable(GL.GL_SAMPLE_MASK)
                GL.glSampleMaski(0, 1 << s)
                with q:
                    gl.draw(quad)
                counts.append(q.result)
                GL.glDisable(GL.GL_SAMPLE_MASK)
            assert counts == [64, 72, 72, 81]
    finally:
        gl.release()
        shader.release()


def test_resolve_matches_llvmpipe_blit() -> None:
    """Random per-sample RGBA8 values (written sample by sample under GL's sample mask)
    resolved by glBlitFramebuffer on the driver and by ``resolve_color``: bit-identical
    (llvmpipe's rule; round-half-up of the integer mean differs at about 4 % of them)."""
    from softocc.pipeline.soft import resolve_color

    mgl, GL = _raw_gl()
    w = h = 64
    try:
        fb, _ = _ms_target(GL, w, h)
        ss = mgl.framebuffer(color_attachments=[mgl.renderbuffer((w, h), 4)])
        prog = mgl.program(
            vertex_shader="#version 330\nin vec2 p; void main() { gl_Position = vec4(p, 0, 1); }",
            fragment_shader="#version 330\nuniform usampler2D t; out vec4 o;\nvoid main() "
                            "{ o = vec4(texelFetch(t, ivec2(gl_FragCoord.xy), 0)) / 255.0; }")
        vbo = mgl.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
        vao = mgl.vertex_array(prog, [(vbo, "2f", "p")])
        rng = np.random.default_rng(7)
        vals = rng.integers(0, 256, (4, h, w, 4), dtype=np.uint8)
        vals[:, :4, :4] = rng.integers(0, 3, (4, 4, 4, 4))  # near-ties
        texs = [mgl.texture((w, h), 4, vals[s].tobytes(), dtype="u1") for s in range(4)]
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fb)
        GL.glViewport(0, 0, w, h)
        for cap in (GL.GL_SCISSOR_TEST, GL.GL_DEPTH_TEST, GL.GL_STENCIL_TEST, GL.GL_BLEND,
                    GL.GL_CULL_FACE):
            GL.glDisable(cap)
        GL.glColorMaski(0, True, True, True, True)
        GL.glDrawBuffers(1, [GL.GL_COLOR_ATTACHMENT0])
        GL.glEnable(GL.GL_MULTISAMPLE)
        GL.glEnable(GL.GL_SAMPLE_MASK)
        for s in range(4):
            GL.glSampleMaski(0, 1 << s)
            texs[s].use(0)
            prog["t"].value = 0
            vao.render(4)  # GL_TRIANGLES
        GL.glDisable(GL.GL_SAMPLE_MASK)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fb)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, ss.glo)
        GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST)
        got = np.frombuffer(ss.read(components=4), np.uint8).reshape(h, w, 4)
        want = resolve_color(vals)
        assert int((got != want).sum()) == 0
        naive = (vals.astype(int).sum(0) + 2) // 4
        assert (got != naive).mean() > 0.01  # the rule matters
        for obj in (*texs, vao, vbo, prog, ss):
            obj.release()
        GL.glDeleteFramebuffers(1, [fb])
    finally:
        _release_raw(mgl)


def test_per_sample_depth_matches_llvmpipe() -> None:
    """Every sample's depth (read back from a multisample depth texture with texelFetch)
    after random overlapping triangles with random w: the software backend's planes at the
    sample positions give llvmpipe's bits exactly."""
    mgl, GL = _raw_gl()
    w = h = 48
    rng = np.random.default_rng(3)
    tris = rng.uniform(-1.3, 1.3, (24, 3, 4)).astype(np.float32)
    tris[..., 3] = rng.uniform(0.6, 1.8, (24, 3))
    tris[..., :3] *= tris[..., 3:]
    tris[..., 2] = rng.uniform(-0.9, 0.9, (24, 3)) * tris[..., 3]
    try:
        fb, dtex = _ms_target(GL, w, h, depth_texture=True)
        prog = mgl.program(
            vertex_shader="#version 330\nin vec4 p; void main() { gl_Position = p; }",
            fragment_shader="#version 330\nout vec4 o; void main() { o = vec4(1); }")
        vbo = mgl.buffer(tris.tobytes())
        vao = mgl.vertex_array(prog, [(vbo, "4f", "p")])
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fb)
        GL.glViewport(0, 0, w, h)
        for cap in (GL.GL_SCISSOR_TEST, GL.GL_STENCIL_TEST, GL.GL_BLEND, GL.GL_CULL_FACE,
                    GL.GL_SAMPLE_MASK, GL.GL_DEPTH_CLAMP):
            GL.glDisable(cap)
        GL.glEnable(GL.GL_MULTISAMPLE)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_ALWAYS)
        GL.glDepthMask(True)
        GL.glClearDepth(1.0)
        GL.glClear(GL.GL_DEPTH_BUFFER_BIT)
        vao.render(4)  # GL_TRIANGLES
        GL.glDisable(GL.GL_DEPTH_TEST)
        rd = mgl.program(
            vertex_shader="#version 330\nin vec4 p; void main() { gl_Position = p; }",
            fragment_shader="#version 330\nuniform sampler2DMS d; uniform int s; out uvec4 o;"
                            "\nvoid main() { o = uvec4(floatBitsToUint(texelFetch(d, "
                            "ivec2(gl_FragCoord.xy), s).r)); }")
        quad = mgl.buffer(np.array([-1, -1, 0, 1, 3, -1, 0, 1, -1, 3, 0, 1],
                                   np.float32).tobytes())
        vr = mgl.vertex_array(rd, [(quad, "4f", "p")])
        out = mgl.framebuffer(color_attachments=[mgl.texture((w, h), 1, dtype="u4")])
        # Bound by raw GL: moderngl rebinds the framebuffer it last .use()d, which must not
        # be one released here.
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, out.glo)
        GL.glActiveTexture(GL.GL_TEXTURE0)
        GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, dtex)
        rd["d"].value = 0
        got = []
        for s in range(4):
            rd["s"].value = s
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, out.glo)  # (a read rebinds moderngl's)
            vr.render(4)
            got.append(np.frombuffer(out.read(components=1, dtype="u4"),
                                     np.uint32).reshape(h, w).view(np.float32))
        for obj in (vao, vbo, prog, vr, quad, rd, out):
            obj.release()
        GL.glDeleteFramebuffers(1, [fb])
        GL.glDeleteTextures(1, [dtex])
    finally:
        _release_raw(mgl)
    soft = softocc.create_context(w, h, samples=4)
    soft.depth_test = True
    soft.depth_func = "always"
    soft.draw(soft.mesh(tris.reshape(-1, 4), np.arange(72, dtype=np.int32).reshape(24, 3)))
    depth, _, _ = soft.read_samples()
    covered = sum(int((g != 1).sum()) for g in got)
    assert covered > 2000
    for s in range(4):
        np.testing.assert_array_equal(depth[s].view(np.uint32), got[s].view(np.uint32))


@pytest.mark.parametrize("target", softocc.QUERY_TARGETS)
def test_multisample_deqp_occlusion_matrix(target: str) -> None:
    """The dEQP occlusion matrix (test_moderngl_deqp: 31 occluder combinations of scissor,
    depth writes, scissored depth clears, stencil writes, scissored stencil clears) at
    4x: the query agrees with the samples the framebuffer shows (per sample, from
    read_samples: a pixel has recorded samples iff one of its samples shows the target;
    any_samples_passed is True iff one does), and both backends give the same results
    and the same resolved color buffers."""
    from . import test_moderngl_deqp as deqp

    require_gl()
    soft = softocc.create_context(deqp.W, deqp.H, samples=SAMPLES)
    gl = shader_scissor_context(deqp.W, deqp.H)
    green = np.array([0, 255, 0, 255], np.uint8)
    partial = 0
    try:
        for occluders in deqp.COMBOS:
            for it in range(2):
                seed = sum(ord(c) for c in "".join(occluders)) * 1000 + it
                result, shown, frags = deqp.case(soft, occluders, target, seed)
                samples_shown = (soft.read_samples()[2] == green).all(axis=3)  # (4, H, W)
                any_shown = samples_shown.any(axis=0)
                where = f"{'+'.join(occluders)} {target} iteration {it}"
                if target == "samples_passed":
                    assert frags.sum() == result, where
                    assert np.array_equal(frags > 0, any_shown), where
                    assert (frags >= samples_shown.sum(axis=0)).all(), where
                    partial += int(((frags > 0) & (frags < 4)).sum())
                elif target == "any_samples_passed":
                    assert result == bool(any_shown.any()), where
                else:
                    assert result or not any_shown.any(), where
                gl_result, gl_shown, gl_frags = deqp.case(gl, occluders, target, seed)
                assert gl_result == result, where
                assert np.array_equal(gl.read_color(), soft.read_color()), where
                if frags is not None:
                    assert np.array_equal(gl_frags, frags), where
    finally:
        gl.release()
    if target == "samples_passed":
        assert partial > 100  # edge pixels with some of their samples passed
