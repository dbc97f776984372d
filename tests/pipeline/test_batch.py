"""Batches: J jobs of one recorded command list give, per job, exactly what the same calls
made one by one on a fresh context (with the same framebuffer and state) give."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

import softocc
from softocc import GLError
from tests.helpers import QUAD_TRIS, quad, quad_positions

W = H = 16

# A cube [-1, 1]^3, 12 triangles wound counter-clockwise seen from outside.
CUBE_POS = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], np.float32)
CUBE_TRIS = np.array([
    [0, 2, 3], [0, 3, 1],  # z = -1
    [4, 5, 7], [4, 7, 6],  # z = +1
    [0, 1, 5], [0, 5, 4],  # y = -1
    [2, 6, 7], [2, 7, 3],  # y = +1
    [0, 4, 6], [0, 6, 2],  # x = -1
    [1, 3, 7], [1, 7, 5],  # x = +1
], np.int32)


def perspective(fovy: float = 60.0, aspect: float = 1.0, near: float = 0.5,
                far: float = 20.0) -> np.ndarray:
    f = 1.0 / np.tan(np.radians(fovy) / 2)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])


def model(t, s, angle=0.0) -> np.ndarray:
    c, sn = np.cos(angle), np.sin(angle)
    m = np.array([[c, 0, sn, 0], [0, 1, 0, 0], [-sn, 0, c, 0], [0, 0, 0, 1]]) * s
    m[:3, 3] = t
    m[3] = [0, 0, 0, 1]
    return m


def job_matrices(J: int, seed: int = 7) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    P = perspective()

    def mats(tz_lo, tz_hi, s_lo, s_hi, txy):
        out = []
        for _ in range(J):
            t = [rng.uniform(-txy, txy), rng.uniform(-txy, txy), rng.uniform(tz_lo, tz_hi)]
            out.append(P @ model(t, rng.uniform(s_lo, s_hi), rng.uniform(-1, 1)))
        return np.array(out, np.float32)

    return {
        # occluders, some crossing the near plane (z = -0.5): clipped in the pipeline
        "occ": mats(-5.0, -0.9, 0.5, 1.2, 1.0),
        "probe": mats(-7.0, -4.0, 0.4, 0.9, 1.5),
        "probe2": mats(-8.0, -1.5, 0.2, 0.6, 2.5),
    }


def setup(ctx) -> None:
    """The framebuffer and state every job (and every fresh context) starts from."""
    ctx.clear(color=(0.1, 0.2, 0.3, 0.4), depth=1.0, stencil=0)
    ctx.scissor = (0, 0, W // 2, H)
    ctx.clear(stencil=1)
    ctx.scissor = (0, 10, W, 6)
    ctx.clear(depth=0.97)
    ctx.scissor = None
    ctx.depth_test = True


def script(c, M: dict, E: dict, batch: bool) -> list:
    """The command list; ``M``/``E`` hold per-job arrays (batch) or one job's values."""
    def draw(mesh, mvp=None, enabled=None, **kw):
        if batch:
            c.draw(mesh, mvp=mvp, enabled=enabled, **kw)
        elif enabled is None or enabled:
            c.draw(mesh, mvp=mvp, **kw)

    cube = c.mesh(CUBE_POS, CUBE_TRIS, name="cube")
    plane = c.mesh(quad_positions(0.9), QUAD_TRIS, name="far plane")
    tilted = c.mesh(np.array([[-1, -1, 0.8, 1], [1, -1, -0.6, 1], [1, 1, 0.2, 2],
                              [-1, 1, 0.5, 1.5]], np.float32), QUAD_TRIS, name="tilted")
    shared = (perspective() @ model([0.3, -0.2, -3.0], 0.7, 0.4)).astype(np.float32)

    draw(cube, M["occ"], color=(1, 0, 0, 1))
    c.stencil_test = True
    c.stencil_func("==", 1, face="front")
    c.stencil_func("!=", 1, 0x0F, face="back")
    c.stencil_op("keep", "incr", "replace", face="front")
    c.stencil_op("invert", "keep", "incr_wrap", face="back")
    q1 = c.query("samples_passed", record=True)
    with q1:
        c.depth_mask = False
        draw(cube, M["probe"])
        draw(plane, enabled=E["a"])
        draw(cube, shared, enabled=E["b"])
    c.depth_mask = True
    c.stencil_test = False
    q2 = c.query("any_samples_passed")
    with q2:
        c.cull_face = "back"
        draw(cube, M["probe2"])
    c.cull_face = None
    with c.conditional_render(q2):
        c.scissor = (2, 2, 12, 12)
        c.clear(color=(0, 1, 0, 1), stencil=5)
        c.scissor = None
        c.color_mask = (True, False, True, False)
        draw(tilted, M["occ"], colors=np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]))
        c.color_mask = (True, True, True, True)
    q3 = c.query("samples_passed", record=True)
    with q3:
        c.stencil_test = True
        c.stencil_func("==", 5)
        c.stencil_op("keep", "keep", "keep")
        c.depth_func = "<="
        draw(plane)
        c.stencil_test = False
        draw(cube, M["probe"])
    q4 = c.query("any_samples_passed_conservative")
    with q4:
        c.front_face = "cw"
        c.cull_face = "back"  # the cube's inner faces
        c.depth_func = "always"
        draw(cube, M["probe2"], enabled=E["b"])
    c.cull_face = None
    c.front_face = "ccw"
    with c.conditional_render(q4):
        c.clear(depth=0.0)
    with q1:  # re-begun: reset per job
        c.depth_func = "<="
        draw(cube, M["occ"])
        draw(tilted, M["probe"])
    q5 = c.query("samples_passed")
    with q5:
        c.viewport = (4, 0, 12, 12)
        draw(plane)
        c.viewport = (0, 0, W, H)
    return [q1, q2, q3, q4, q5]


def test_batch_equals_one_by_one_on_fresh_contexts():
    J = 48
    M = job_matrices(J)
    rng = np.random.default_rng(3)
    E = {"a": rng.random(J) < 0.5, "b": rng.random(J) < 0.7}

    ctx = softocc.create_context(W, H)
    setup(ctx)
    before = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    state_before = ctx._state.describe()
    b = ctx.batch(J)
    qs = script(b, M, E, batch=True)
    b.run()
    results = [q.result for q in qs]
    frags = {0: qs[0].fragments, 2: qs[2].fragments}
    assert results[0].shape == (J,) and results[0].dtype == np.int64
    assert results[1].dtype == bool and results[3].dtype == bool
    assert frags[0].shape == (J, H, W) and frags[0].dtype == np.uint32

    # the context's own framebuffer and state are unchanged by the batch
    for a, c in zip(before, (ctx.read_color(), ctx.read_depth(), ctx.read_stencil()),
                    strict=True):
        np.testing.assert_array_equal(a, c)
    assert ctx._state.describe() == state_before

    # the scene exercises both outcomes of each conditional render, and clipping
    assert results[1].any() and not results[1].all()
    assert results[3].any() and not results[3].all()
    assert (results[0] > 0).any() and (results[2] > 0).any()
    clip = np.einsum("jik,vk->jvi", M["occ"], np.c_[CUBE_POS, np.ones(8)])
    outside_near = clip[..., 2] < -clip[..., 3]
    assert (outside_near.any(1) & ~outside_near.all(1)).sum() >= 3  # cubes cut by near

    for j in range(J):
        one = softocc.create_context(W, H)
        setup(one)
        np.testing.assert_array_equal(one.read_depth(), before[1])
        one_qs = script(one, {k: v[j] for k, v in M.items()},
                        {k: bool(v[j]) for k, v in E.items()}, batch=False)
        got = [r[j] for r in results]
        want = [q.result for q in one_qs]
        assert got == want, f"job {j}"
        np.testing.assert_array_equal(frags[0][j], one_qs[0].fragments, err_msg=f"job {j}")
        np.testing.assert_array_equal(frags[2][j], one_qs[2].fragments, err_msg=f"job {j}")
        assert int(frags[0][j].sum()) == results[0][j]


def test_per_job_mvp_and_enabled_hand_values():
    ctx = softocc.create_context(8, 8)
    J = 5
    mvps = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    mvps[:, 0, 3] = [0.0, 0.5, 1.0, 2.0, -0.25]  # shift right by 2 columns per 0.5
    b = ctx.batch(J)
    m = quad(b)
    q = b.query()
    with q:
        b.draw(m, mvp=mvps)
    qe = b.query()
    with qe:
        b.draw(m, enabled=np.array([True, False, True, False, False]))
        b.draw(m, mvp=np.eye(4), enabled=np.array([False, False, True, True, False]))
    assert q.result.tolist() == [64, 48, 32, 0, 56]
    assert qe.result.tolist() == [64, 0, 128, 64, 0]
    assert b.jobs == J


def test_batch_conditional_render_and_clears_per_job():
    ctx = softocc.create_context(8, 8)
    b = ctx.batch(3)
    m = quad(b)
    gate = b.query("any_samples_passed")
    with gate:
        b.draw(m, enabled=np.array([True, False, True]))
    with b.conditional_render(gate):
        b.clear(stencil=1)
        b.draw(m, color=(0, 1, 0, 1))
    b.stencil_test = True
    b.stencil_func("==", 1)
    q = b.query(record=True)
    with q:
        b.draw(m)
    assert gate.result.tolist() == [True, False, True]
    assert q.result.tolist() == [64, 0, 64]
    assert q.fragments.sum(axis=(1, 2)).tolist() == [64, 0, 64]


def test_batch_jobs_start_from_framebuffer_at_run_time():
    ctx = softocc.create_context(8, 8)
    ctx.depth_test = True
    b = ctx.batch(2)
    q = b.query()
    with q:
        b.draw(quad(b, 0.0))
    ctx.draw(quad(ctx, -0.5, x0=-1, x1=0))  # after recording, before running
    assert q.result.tolist() == [32, 32]


def test_batch_state_starts_as_context_state_and_stays_separate():
    ctx = softocc.create_context(8, 8)
    ctx.depth_test = True
    ctx.clear(depth=0.5)
    b = ctx.batch(1)
    ctx.depth_test = False  # changing the context afterwards does not reach the batch
    assert b.depth_test is True
    b.depth_func = ">"
    assert ctx.depth_func == "<"
    q = b.query()
    with q:
        b.draw(quad(b, 0.0))  # 0.5 > 0.5 fails
    assert q.result.tolist() == [0]


def test_batch_meshes_belong_to_the_context():
    ctx = softocc.create_context(8, 8)
    other = softocc.create_context(8, 8)
    b = ctx.batch(2)
    m = b.mesh(quad_positions(0.0), QUAD_TRIS)
    ctx.draw(m)  # usable on the context itself
    with pytest.raises(ValueError, match="belongs to another context"):
        b.draw(other.mesh(quad_positions(0.0), QUAD_TRIS))


def test_batch_run_on_exit_and_run_once():
    ctx = softocc.create_context(8, 8)
    with ctx.batch(2) as b:
        q = b.query()
        with q:
            b.draw(quad(b))
        assert q.available is False  # not run yet
    assert q.available is True
    assert q.result.tolist() == [64, 64]
    b.run()  # a second run is a no-op
    assert q.result.tolist() == [64, 64]


def test_result_triggers_run():
    ctx = softocc.create_context(8, 8)
    b = ctx.batch(2)
    q = b.query()
    with q:
        b.draw(quad(b))
    assert q.available is False
    assert q.result.tolist() == [64, 64]  # runs the batch
    assert q.available is True
    with pytest.raises(ValueError, match="already run"):
        b.draw(quad(b))


def test_fragments_trigger_run():
    ctx = softocc.create_context(8, 8)
    b = ctx.batch(2)
    q = b.query(record=True)
    with q:
        b.draw(quad(b, x0=0), mvp=np.stack([np.eye(4), np.eye(4)]))
    f = q.fragments
    assert f.shape == (2, 8, 8) and (f[:, :, 4:] == 1).all() and (f[:, :, :4] == 0).all()


def test_batch_query_log():
    ctx = softocc.create_context(8, 8, log_queries=True)
    b = ctx.batch(3)
    m = quad(b)
    q = b.query("any_samples_passed")
    with q:
        b.draw(m, enabled=np.array([False, True, False]))
        b.draw(m, enabled=np.array([False, False, False]))
    assert len(ctx.query_log) == 0  # logged when the batch runs
    b.run()
    (entry,) = ctx.query_log.entries
    assert {k: entry[k] for k in ("index", "target", "jobs", "result")} == {
        "index": 0, "target": "any_samples_passed", "jobs": 3, "result": [False, True, False]}
    # Per-draw passed counts are not known inside a batch; mesh and state are.
    assert [(d["mesh"], d["triangles"], d["passed"]) for d in entry["draws"]] == [
        (m.name, 2, None), (m.name, 2, None)]
    assert entry["draws"][0]["state"]["viewport"] == [0, 0, 8, 8]


# ---------------------------------------------------------------------------------------
# errors
@pytest.mark.parametrize("shape", [(4, 4, 4), (6, 4, 4), (5, 3, 3), (5, 4, 3), (5, 16)])
def test_batch_wrong_mvp_shape(shape):
    ctx = softocc.create_context(8, 8)
    b = ctx.batch(5)
    with pytest.raises(ValueError, match="mvp must have shape"):
        b.draw(quad(b), mvp=np.zeros(shape))


def test_batch_mvp_nan():
    b = softocc.create_context(8, 8).batch(2)
    m = np.stack([np.eye(4), np.eye(4)])
    m[1, 2, 2] = np.nan
    with pytest.raises(ValueError, match="mvp holds 1 NaN"):
        b.draw(quad(b), mvp=m)


@pytest.mark.parametrize("enabled", [np.ones(4, bool), np.ones((5, 1), bool), np.ones(5, int),
                                     np.ones(5, np.uint8), [1, 0, 1, 0, 1], True])
def test_batch_enabled_wrong_shape_or_dtype(enabled):
    b = softocc.create_context(8, 8).batch(5)
    with pytest.raises(ValueError, match=r"enabled must be a \(5,\) bool array"):
        b.draw(quad(b), enabled=enabled)


def test_batch_enabled_list_of_bools_ok():
    b = softocc.create_context(8, 8).batch(2)
    q = b.query()
    with q:
        b.draw(quad(b), enabled=[True, False])
    assert q.result.tolist() == [64, 0]


@pytest.mark.parametrize("jobs", [0, -1, 2.0, True, "3"])
def test_batch_bad_job_count(jobs):
    with pytest.raises(ValueError, match="job"):
        softocc.create_context(8, 8).batch(jobs)


def test_batch_recording_after_run():
    ctx = softocc.create_context(8, 8)
    b = ctx.batch(2)
    m = quad(b)
    q = b.query()
    with q:
        b.draw(m)
    b.run()
    with pytest.raises(ValueError, match="already run"):
        b.draw(m)
    with pytest.raises(ValueError, match="already run"):
        b.clear(depth=0.5)
    with pytest.raises(ValueError, match="already run"):
        b.query().begin()
    with pytest.raises(ValueError, match="already run"), b.conditional_render(q):
        pass
    assert q.result.tolist() == [64, 64]


def test_batch_run_with_active_query():
    b = softocc.create_context(8, 8).batch(2)
    q = b.query()
    q.begin()
    b.draw(quad(b))
    with pytest.raises(ValueError, match="while one of its queries is active"):
        b.run()
    with pytest.raises(GLError):
        q.result  # noqa: B018 - reading an active query is a GL error, even in a batch
    q.end()
    assert q.result.tolist() == [64, 64]


def test_batch_gl_errors_match_context():
    b = softocc.create_context(8, 8).batch(2)
    q1, q2 = b.query(), b.query("any_samples_passed")
    q1.begin()
    with pytest.raises(GLError) as e:
        q2.begin()
    assert e.value.name == "INVALID_OPERATION"
    with pytest.raises(GLError) as e, b.conditional_render(q1):
        pass
    assert e.value.name == "INVALID_OPERATION"
    q1.end()
    with pytest.raises(GLError) as e, b.conditional_render(q2):
        pass
    assert e.value.name == "INVALID_VALUE"


def test_batch_query_log_of_a_rebegun_query_keeps_each_result():
    """Each end of a query is one log entry with the result of that begin/end pair, as on
    a context; a batch query begun twice must not log its last result twice."""
    ctx = softocc.create_context(8, 8, log_queries=True)
    b = ctx.batch(2)
    q = b.query()
    with q:
        b.draw(quad(b))
    with q:
        b.draw(quad(b, x0=0.5))
        b.draw(quad(b, x0=0.5), enabled=np.array([True, False]))
    b.run()
    assert [e["result"] for e in ctx.query_log] == [[64, 64], [32, 16]]
    assert [len(e["draws"]) for e in ctx.query_log] == [1, 2]
    assert q.result.tolist() == [32, 16]

    one = softocc.create_context(8, 8, log_queries=True)
    q1 = one.query()
    with q1:
        one.draw(quad(one))
    with q1:
        one.draw(quad(one, x0=0.5))
    assert [e["result"] for e in one.query_log] == [64, 16]


def test_batch_query_log_saves_as_json_and_csv(tmp_path):
    ctx = softocc.create_context(8, 8, log_queries=True)
    q0 = ctx.query()
    with q0:
        ctx.draw(quad(ctx))
    b = ctx.batch(2)
    q = b.query("any_samples_passed")
    with q:
        b.draw(quad(b), enabled=np.array([True, False]))
    b.run()
    log = ctx.query_log
    assert [e["index"] for e in log] == [0, 1]
    assert softocc.QueryLog.load(log.save(tmp_path / "log.json")).entries == log.entries
    text = log.save(tmp_path / "log.csv").read_text()  # a batch entry holds a draw count
    rows = list(csv.reader(io.StringIO(text)))[1:]
    assert rows[0][:3] == ["0", "samples_passed", "64"]
    assert rows[-1][:3] == ["1", "any_samples_passed", "[true, false]"]
