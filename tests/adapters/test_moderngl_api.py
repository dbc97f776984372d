"""The moderngl adapter's API: readback layout, errors, batches, query logs, contexts."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

import softocc
from softocc import GLError

from .gl_support import gl_factory, make_gl, renderer, require_gl  # noqa: F401 - fixture

TRI = np.array([[-1, -1, 0.5], [1, -1, 0.5], [-1, 1, 0.5]], dtype=np.float32)
TRIS = [[0, 1, 2]]


def both(width: int = 16, height: int = 8, **options: object) -> list:
    return [softocc.create_context(width, height, **options), make_gl(width, height, **options)]


def test_renderer_reported(capsys: pytest.CaptureFixture) -> None:
    """ctx.renderer is GL_RENDERER (printed, so the test log says which GL ran)."""
    ctx = make_gl(4, 4)
    assert isinstance(ctx.renderer, str) and ctx.renderer
    assert ctx.renderer == renderer()
    assert ctx.backend == "moderngl"
    assert ctx.conservative_target in ("GL_ANY_SAMPLES_PASSED_CONSERVATIVE",
                                       "GL_ANY_SAMPLES_PASSED")
    with capsys.disabled():
        print(f"\nGL renderer: {ctx.renderer} ({ctx.gl_version}); conservative queries use "
              f"{ctx.conservative_target}")
    ctx.release()


def test_create_context_dispatch() -> None:
    """create_context(backend='moderngl') makes a headless standalone EGL context."""
    require_gl()
    ctx = softocc.create_context(8, 4, backend="moderngl")
    try:
        assert ctx.size == (8, 4)
        assert ctx.renderer
    finally:
        ctx.release()


def test_initial_buffers_and_layout(gl_factory) -> None:  # noqa: F811 - fixture
    """Initial color 0, depth 1, stencil 0; same shapes, dtypes and row order as soft."""
    soft = softocc.create_context(16, 8)
    gl = gl_factory(16, 8)
    for ctx in (soft, gl):
        assert ctx.read_color().shape == (8, 16, 4) and ctx.read_color().dtype == np.uint8
        assert ctx.read_depth().shape == (8, 16) and ctx.read_depth().dtype == np.float32
        assert ctx.read_stencil().shape == (8, 16) and ctx.read_stencil().dtype == np.uint8
        assert not ctx.read_color().any()
        assert (ctx.read_depth() == 1.0).all()
        assert not ctx.read_stencil().any()
    # A triangle in the lower left: row 0 is the bottom row.
    for ctx in (soft, gl):
        ctx.depth_test = True
        ctx.stencil_test = True
        ctx.stencil_op("keep", "keep", "replace")
        ctx.stencil_func("always", 3)
        ctx.draw(ctx.mesh(TRI, TRIS), color=(1, 0, 0, 1))
    for read in ("read_color", "read_depth", "read_stencil"):
        a, b = getattr(soft, read)(), getattr(gl, read)()
        assert np.array_equal(a, b), read
    c = gl.read_color()
    assert c[0, 0, 0] == 255 and c[-1, -1, 0] == 0
    assert gl.read_stencil()[0, 0] == 3


def test_flat_colors_exact(gl_factory) -> None:  # noqa: F811
    """Every 8-bit value of a flat color and of a clear color survives exactly."""
    gl = gl_factory(256, 1)
    soft = softocc.create_context(256, 1)
    m_soft = soft.mesh(TRI, TRIS)
    m_gl = gl.mesh(TRI, TRIS)
    for k in range(256):
        v = k / 255.0
        for ctx, m in ((soft, m_soft), (gl, m_gl)):
            ctx.viewport = (k, 0, 1, 1)
            ctx.scissor = (k, 0, 1, 1)
            ctx.clear(color=(v, 1 - v, v, 1))
            ctx.viewport = (k, 0, 2, 2)
            ctx.draw(m, color=(v, v * 0.5, 1 - v, (v + 0.3) % 1.0))
    assert np.array_equal(soft.read_color(), gl.read_color())


# ---- error parity ----------------------------------------------------------------------

def _misuse_cases() -> dict:
    def begin_twice(ctx):
        ctx.query().begin()
        ctx.query("any_samples_passed").begin()

    def end_none(ctx):
        ctx.query().end()

    def result_never(ctx):
        return ctx.query().result

    def result_active(ctx):
        q = ctx.query()
        q.begin()
        return q.result

    def available_active(ctx):
        q = ctx.query()
        q.begin()
        return q.available

    def fragments_unrecorded(ctx):
        q = ctx.query()
        with q:
            pass
        return q.fragments

    def cond_never_begun(ctx):
        with ctx.conditional_render(ctx.query()):
            pass

    def cond_active(ctx):
        q = ctx.query()
        q.begin()
        with ctx.conditional_render(q):
            pass

    def cond_nested(ctx):
        q = ctx.query()
        with q:
            pass
        with ctx.conditional_render(q), ctx.conditional_render(q):
            pass

    def begin_cond_query(ctx):
        q = ctx.query()
        with q:
            pass
        with ctx.conditional_render(q):
            q.begin()

    def end_other(ctx):
        a, b = ctx.query(), ctx.query()
        a.begin()
        b.end()

    def foreign_mesh(ctx):
        other = softocc.create_context(4, 4)
        ctx.draw(other.mesh(TRI, TRIS))

    def bad_func(ctx):
        ctx.depth_func = "sometimes"

    def bad_stencil_op(ctx):
        ctx.stencil_op("keep", "keep", "explode")

    def bad_face(ctx):
        ctx.stencil_func("always", 0, 0xFF, face="side")

    def bad_mvp(ctx):
        ctx.draw(ctx.mesh(TRI, TRIS), mvp=np.eye(3))

    def bad_colors(ctx):
        ctx.draw(ctx.mesh(TRI, TRIS), colors=np.ones((2, 4)))

    def nan_clear(ctx):
        ctx.clear(depth=float("nan"))

    def bad_target(ctx):
        ctx.query("time_elapsed")

    def bad_viewport(ctx):
        ctx.viewport = (0, 0, -1, 4)

    def bad_batch_mvp(ctx):
        b = ctx.batch(3)
        b.draw(ctx.mesh(TRI, TRIS), mvp=np.zeros((2, 4, 4)))

    return {k: v for k, v in locals().items() if callable(v)}


MISUSE = _misuse_cases()


@pytest.mark.parametrize("name", sorted(MISUSE))
def test_error_parity(name: str) -> None:
    """The same exception type, GL error name and message on both backends."""
    require_gl()
    errors = []
    for ctx in both():
        with pytest.raises((GLError, ValueError)) as info:
            MISUSE[name](ctx)
        e = info.value
        errors.append((type(e), getattr(e, "name", None), re.sub(r"mesh\d+", "mesh#", str(e))))
        if isinstance(ctx, softocc.BaseContext) and ctx.backend == "moderngl":
            ctx.release()
    assert errors[0] == errors[1]


def test_context_usable_after_errors(gl_factory) -> None:  # noqa: F811
    """A rejected command leaves the GL context consistent (no stray GL error or state)."""
    soft = softocc.create_context(8, 8)
    gl = gl_factory(8, 8)
    for ctx in (soft, gl):
        q = ctx.query()
        q.begin()
        with pytest.raises(GLError):
            ctx.query().begin()
        ctx.depth_test = True
        ctx.draw(ctx.mesh(TRI, TRIS))
        q.end()
        with pytest.raises(GLError):
            q.end()
    assert soft.query_log.entries == gl.query_log.entries
    assert np.array_equal(soft.read_depth(), gl.read_depth())


# ---- queries ---------------------------------------------------------------------------

def test_query_log_parity() -> None:
    """log_queries=True: every entry (result, per-draw passed counts, state) is equal."""
    require_gl()
    logs = []
    for ctx in both(32, 32, log_queries=True):
        m = ctx.mesh(TRI, TRIS, name="tri")
        ctx.depth_test = True
        q = ctx.query()
        with q:
            ctx.draw(m)
            ctx.draw(m, mvp=np.diag([0.5, 0.5, 1, 1]))
        ctx.depth_func = "<="
        q2 = ctx.query("any_samples_passed_conservative", record=True)
        with q2:
            ctx.draw(m)
        with ctx.conditional_render(q2):
            q3 = ctx.query("any_samples_passed")
            with q3:
                ctx.draw(m, mvp=np.diag([0.5, 0.5, 1, 1]))
        ctx.depth_func = "never"
        q4 = ctx.query()
        with q4:
            ctx.draw(m)
        with ctx.conditional_render(q4):
            ctx.clear(color=(1, 1, 1, 1))
            q5 = ctx.query()
            with q5:
                ctx.draw(m)
        logs.append((ctx.query_log.entries, q2.fragments.copy(), ctx.read_color()))
        if ctx.backend == "moderngl":
            ctx.release()
    assert logs[0][0] == logs[1][0]
    assert len(logs[0][0]) == 5
    assert np.array_equal(logs[0][1], logs[1][1])
    assert np.array_equal(logs[0][2], logs[1][2])


def test_results_read_lazily_and_available(gl_factory) -> None:  # noqa: F811
    """Results are read when asked; available becomes True; re-begin resets."""
    gl = gl_factory(16, 16)
    m = gl.mesh(TRI, TRIS)
    q = gl.query()
    with q:
        gl.draw(m)
    assert q.result == 120  # the lower-left half of 16 x 16 without the diagonal
    assert q.available
    q.begin()
    q.end()
    assert q.result == 0
    rec = gl.query(record=True)
    with rec:
        gl.draw(m)
        gl.draw(m)
    assert rec.fragments.dtype == np.uint32 and rec.fragments.shape == (16, 16)
    assert rec.fragments.max() == 2 and rec.fragments.sum() == rec.result == 240


def test_contexts_sharing_one_gl_context(gl_factory) -> None:  # noqa: F811
    """Interleaved commands on two contexts that share one GL context do not leak state."""
    a, b = gl_factory(16, 16), gl_factory(16, 16)
    ref = softocc.create_context(16, 16)
    ma, mb, mr = a.mesh(TRI, TRIS), b.mesh(TRI, TRIS), ref.mesh(TRI, TRIS)
    a.depth_test = True
    ref.depth_test = True
    b.scissor = (0, 0, 4, 4)
    qa, qb, qr = a.query(), b.query(), ref.query()
    qa.begin()
    qb.begin()  # a different context: its own binding point
    qr.begin()
    for _ in range(2):
        a.draw(ma)
        b.draw(mb)
        ref.draw(mr)
    qa.end()
    qb.end()
    qr.end()
    assert qa.result == qr.result == 120  # the second draw fails '<'
    assert qb.result == 2 * 16  # the 4 x 4 scissor box lies inside the triangle
    assert np.array_equal(a.read_depth(), ref.read_depth())


# ---- batches ---------------------------------------------------------------------------

def _batch_program(ctx: softocc.BaseContext, mvps: np.ndarray, enabled: np.ndarray) -> dict:
    rng = np.random.default_rng(7)
    occ = ctx.mesh(rng.uniform(-1, 1, (30, 3)).astype(np.float32),
                   np.arange(30, dtype=np.int32).reshape(10, 3), name="occluders")
    light = ctx.mesh(TRI, TRIS, name="light")
    ctx.depth_test = True
    ctx.draw(occ, color=(0.2, 0.3, 0.4, 1))  # the parent framebuffer the jobs start from
    before = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    J = len(mvps)
    b = ctx.batch(J)
    b.clear(depth=1.0)
    b.scissor = (2, 2, 20, 20)
    b.clear(stencil=3)
    b.scissor = None
    b.draw(occ, mvp=mvps, enabled=enabled)
    b.depth_mask = False
    q = b.query()
    with q:
        b.draw(light, mvp=mvps)
    b.stencil_test = True
    b.stencil_func("==", 3)
    q2 = b.query("any_samples_passed", record=True)
    with q2:
        b.draw(light, mvp=mvps[::-1].copy())
    with b.conditional_render(q2):
        q3 = b.query(record=True)
        with q3:
            b.draw(occ)
    b.run()
    after = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    unchanged = all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    return {"q": q.result, "q2": q2.result, "q3": q3.result, "f2": q2.fragments,
            "f3": q3.fragments, "unchanged": unchanged, "log": ctx.query_log.entries}


def test_batch_parity() -> None:
    """A batch (per-job mvp and enabled, recorded queries, conditional render) gives the
    same per-job results and fragments on both backends, and leaves the framebuffer."""
    require_gl()
    rng = np.random.default_rng(3)
    J = 12
    mvps = np.stack([np.diag([s, s, 1, 1]) @ np.eye(4) for s in rng.uniform(0.2, 1.5, J)])
    mvps[:, 0, 3] = rng.uniform(-0.5, 0.5, J)
    mvps = mvps.astype(np.float32)
    enabled = rng.random(J) < 0.6
    out = []
    for ctx in both(32, 32, log_queries=True):
        out.append(_batch_program(ctx, mvps, enabled))
        if ctx.backend == "moderngl":
            ctx.release()
    a, b = out
    for k in ("q", "q2", "q3", "f2", "f3"):
        assert np.array_equal(a[k], b[k]), k
    assert a["unchanged"] and b["unchanged"]
    assert a["log"] == b["log"]
    assert a["q"].shape == (J,) and a["f3"].shape == (J, 32, 32)
    assert 0 < int(np.count_nonzero(a["q2"])) < J  # both branches of the condition ran


def test_batch_inside_query_and_condition() -> None:
    """Running a batch while the context has a query active, recording, and a
    conditional render: the context's query still counts all of its own draws."""
    require_gl()
    results = []
    for ctx in both(16, 16):
        m = ctx.mesh(TRI, TRIS)
        ctx.depth_test = True
        ctx.depth_func = "always"
        gate = ctx.query()
        with gate:
            ctx.draw(m)
        q = ctx.query(record=True)
        with ctx.conditional_render(gate):
            q.begin()
            ctx.draw(m)
            b = ctx.batch(2)
            bq = b.query()
            with bq:
                b.draw(m)
            b.run()
            ctx.draw(m, mvp=np.diag([0.5, 0.5, 1, 1]))
            q.end()
        results.append((q.result, q.fragments.copy(), bq.result.tolist(), ctx.read_depth()))
        if ctx.backend == "moderngl":
            ctx.release()
    (ra, fa, ba, da), (rb, fb, bb, db) = results
    assert ra == rb and ba == bb
    assert np.array_equal(fa, fb) and np.array_equal(da, db)


# ---- setup and availability ------------------------------------------------------------

def test_missing_moderngl_message(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without moderngl the backend raises ImportError naming pip install softocc[gl]."""
    from softocc.adapters import moderngl as adapter

    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(ImportError, match=r"pip install softocc\[gl\].*moderngl"):
        adapter.ModernGLContext(4, 4)
    with pytest.raises(ImportError, match=r"softocc\[gl\]"):
        softocc.create_context(4, 4, backend="moderngl")


def test_import_without_gl() -> None:
    """import softocc and the soft backend work when moderngl/PyOpenGL cannot import."""
    code = ("import sys; sys.modules['moderngl'] = None; sys.modules['OpenGL'] = None\n"
            "import softocc\n"
            "ctx = softocc.create_context(4, 4)\n"
            "try:\n"
            "    softocc.create_context(4, 4, backend='moderngl')\n"
            "except ImportError as e:\n"
            "    assert 'pip install softocc[gl]' in str(e), e\n"
            "    print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_device_option(monkeypatch: pytest.MonkeyPatch) -> None:
    """device= / SOFTOCC_GL_DEVICE pick the EGL device; bad values fail clearly."""
    require_gl()
    from softocc.adapters.moderngl import ModernGLContext

    monkeypatch.delenv("GLCONTEXT_DEVICE_INDEX", raising=False)
    ctx = ModernGLContext(4, 4, device=0)
    assert ctx.renderer
    ctx.release()
    with pytest.raises(ValueError, match="EGL device index"):
        ModernGLContext(4, 4, device="gpu0")
    with pytest.raises(ValueError, match="gl_context"):
        ModernGLContext(4, 4, device=0, gl_context=require_gl())
    monkeypatch.setenv("SOFTOCC_GL_DEVICE", "999")
    with pytest.raises(RuntimeError, match="device"):
        ModernGLContext(4, 4)
    monkeypatch.setenv("SOFTOCC_GL_DEVICE", "0")
    ctx = ModernGLContext(4, 4)
    ctx.release()


def test_release() -> None:
    """release() is idempotent; a released context refuses commands."""
    ctx = make_gl(4, 4)
    m = ctx.mesh(TRI, TRIS)
    ctx.release()
    ctx.release()
    with pytest.raises(RuntimeError, match="released"):
        ctx.draw(m)


def test_skip_logic_never_skips_on_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    """gl_support skips without GL on a developer machine, and fails (not skips) when
    CI=true and GL is missing."""
    from . import gl_support

    monkeypatch.setattr(gl_support, "gl_status", lambda: (None, "no GL here"))
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception):
        gl_support.require_gl()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true"):
        gl_support.require_gl()
