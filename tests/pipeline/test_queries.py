"""Occlusion queries, GL's query errors, conditional render, recorded fragments, query log."""

from __future__ import annotations

import csv
import io
import itertools
import json

import numpy as np
import pytest

import softocc
from softocc import QUERY_TARGETS, GLError, QueryLog
from tests.helpers import pixel_rect, quad

W = H = 8


def ctx8(**kw) -> softocc.BaseContext:
    return softocc.create_context(W, H, **kw)


# ---------------------------------------------------------------------------------------
# results
@pytest.mark.parametrize("target,want", [("samples_passed", 24), ("any_samples_passed", True),
                                         ("any_samples_passed_conservative", True)])
def test_targets_result_values_and_types(target, want):
    ctx = ctx8()
    q = ctx.query(target)
    assert q.target == target and q.status == "new"
    with q:
        assert q.status == "active"
        ctx.draw(pixel_rect(ctx, 1, 2, 4, 6))
    assert q.status == "ended"
    assert q.available is True
    assert q.result == want
    assert type(q.result) is type(want)


@pytest.mark.parametrize("target", QUERY_TARGETS)
def test_query_without_draws_is_zero(target):
    ctx = ctx8()
    q = ctx.query(target)
    q.begin()
    q.end()
    want = 0 if target == "samples_passed" else False
    assert q.result == want and type(q.result) is type(want)
    assert q.draws == 0


@pytest.mark.parametrize("target", QUERY_TARGETS)
def test_query_with_only_failing_fragments_is_zero(target):
    ctx = ctx8()
    ctx.depth_test = True
    ctx.clear(depth=0.0)
    q = ctx.query(target)
    with q:
        ctx.draw(quad(ctx))
    assert q.result == (0 if target == "samples_passed" else False)
    assert q.draws == 1


def test_counts_accumulate_over_draws_and_only_inside_the_query():
    ctx = ctx8()
    a = pixel_rect(ctx, 0, 0, 2, 2)
    ctx.draw(a)  # outside any query
    q = ctx.query()
    with q:
        ctx.draw(a)
        ctx.draw(pixel_rect(ctx, 4, 4, 4, 4))
        ctx.draw(a)
    ctx.draw(a)
    assert q.result == 4 + 16 + 4
    assert q.draws == 3


def test_rebegin_resets_count_and_fragments():
    ctx = ctx8()
    q = ctx.query(record=True)
    with q:
        ctx.draw(quad(ctx))
    assert q.result == 64
    with q:
        ctx.draw(pixel_rect(ctx, 0, 0, 1, 1))
    assert q.result == 1
    assert q.fragments.sum() == 1 and q.fragments[0, 0] == 1
    q.begin()
    q.end()
    assert q.result == 0 and q.fragments.sum() == 0 and q.draws == 0


def test_two_queries_in_sequence_are_independent():
    ctx = ctx8()
    q1, q2 = ctx.query(), ctx.query("any_samples_passed")
    with q1:
        ctx.draw(quad(ctx))
    with q2:
        pass
    assert q1.result == 64 and q2.result is False


# ---------------------------------------------------------------------------------------
# GL errors
@pytest.mark.parametrize("first,second", list(itertools.product(QUERY_TARGETS, repeat=2)))
def test_begin_while_another_occlusion_query_active(first, second):
    ctx = ctx8()
    q1, q2 = ctx.query(first), ctx.query(second)
    q1.begin()
    with pytest.raises(GLError, match="INVALID_OPERATION") as e:
        q2.begin()
    assert e.value.name == "INVALID_OPERATION"
    assert q2.status == "new"
    # the failed call changed nothing: q1 is still active and counting
    ctx.draw(pixel_rect(ctx, 0, 0, 3, 1))
    q1.end()
    assert q1.result == (3 if first == "samples_passed" else True)


def test_begin_an_active_query():
    ctx = ctx8()
    q = ctx.query()
    q.begin()
    with pytest.raises(GLError) as e:
        q.begin()
    assert e.value.name == "INVALID_OPERATION"
    assert q.status == "active"
    q.end()


def test_end_with_no_query_active():
    ctx = ctx8()
    q = ctx.query()
    with pytest.raises(GLError, match="no occlusion query active") as e:
        q.end()
    assert e.value.name == "INVALID_OPERATION"
    q.begin()
    q.end()
    with pytest.raises(GLError) as e:
        q.end()  # ending twice
    assert e.value.name == "INVALID_OPERATION"


def test_end_a_query_that_is_not_the_active_one():
    ctx = ctx8()
    q1, q2 = ctx.query(), ctx.query()
    q1.begin()
    with pytest.raises(GLError) as e:
        q2.end()
    assert e.value.name == "INVALID_OPERATION"
    assert q1.status == "active"
    q1.end()


@pytest.mark.parametrize("attr", ["result", "available"])
def test_reading_a_never_begun_query(attr):
    q = ctx8().query()
    with pytest.raises(GLError, match="never begun") as e:
        getattr(q, attr)
    assert e.value.name == "INVALID_OPERATION"


@pytest.mark.parametrize("attr", ["result", "available"])
def test_reading_an_active_query(attr):
    ctx = ctx8()
    q = ctx.query()
    q.begin()
    with pytest.raises(GLError, match="still active") as e:
        getattr(q, attr)
    assert e.value.name == "INVALID_OPERATION"
    q.end()
    assert q.result == 0


def test_fragments_of_never_begun_or_active_recorded_query():
    ctx = ctx8()
    q = ctx.query(record=True)
    with pytest.raises(GLError) as e:
        q.fragments  # noqa: B018
    assert e.value.name == "INVALID_OPERATION"
    q.begin()
    with pytest.raises(GLError) as e:
        q.fragments  # noqa: B018
    assert e.value.name == "INVALID_OPERATION"
    q.end()


def test_glerror_names_and_message():
    e = GLError("INVALID_VALUE", "bad thing")
    assert isinstance(e, RuntimeError)
    assert e.name == "INVALID_VALUE"
    assert str(e) == "GL_INVALID_VALUE: bad thing"
    for name in ("INVALID_ENUM", "INVALID_VALUE", "INVALID_OPERATION"):
        assert GLError(name, "x").name == name
    with pytest.raises(ValueError, match="unknown GL error name"):
        GLError("INVALID_FRAMEBUFFER_OPERATION", "x")


def test_query_of_another_context():
    a, b = ctx8(), ctx8()
    a_q = a.query()
    with a_q:
        pass
    with pytest.raises(ValueError, match="query of this context"), b.conditional_render(a_q):
        pass


# ---------------------------------------------------------------------------------------
# conditional render
def _ended_query(ctx, target, draw_pixels: int):
    q = ctx.query(target)
    with q:
        if draw_pixels:
            ctx.draw(pixel_rect(ctx, 0, 0, draw_pixels, 1))
    return q


@pytest.mark.parametrize("mode", ["wait", "no_wait"])
@pytest.mark.parametrize("target", QUERY_TARGETS)
def test_conditional_render_discards_draws_and_clears_when_zero(target, mode):
    ctx = ctx8()
    ctx.clear(color=(0, 0, 1, 1), depth=0.5, stencil=3)
    q = _ended_query(ctx, target, 0)
    counter = ctx.query()
    with ctx.conditional_render(q, mode):
        with counter:
            ctx.draw(quad(ctx, -0.5), color=(1, 0, 0, 1))
        ctx.clear(color=(0, 1, 0, 1), depth=0.25, stencil=9)
        ctx.clear()
    assert counter.result == 0
    assert (ctx.read_color().reshape(-1, 4) == [0, 0, 255, 255]).all()
    assert (ctx.read_depth() == np.float32(0.5)).all()
    assert (ctx.read_stencil() == 3).all()
    # after the block, commands run again
    ctx.draw(quad(ctx), color=(1, 0, 0, 1))
    assert (ctx.read_color()[..., 0] == 255).all()


@pytest.mark.parametrize("target", QUERY_TARGETS)
def test_conditional_render_performs_draws_and_clears_when_nonzero(target):
    ctx = ctx8()
    q = _ended_query(ctx, target, 1)
    counter = ctx.query()
    with ctx.conditional_render(q):
        ctx.clear(color=(0, 1, 0, 1), depth=0.25, stencil=9)
        with counter:
            ctx.draw(pixel_rect(ctx, 0, 0, 8, 2), color=(1, 0, 0, 1))
    assert counter.result == 16
    img = ctx.read_color()
    assert (img[:2, :, 0] == 255).all() and (img[2:].reshape(-1, 4) == [0, 255, 0, 255]).all()
    assert (ctx.read_depth() == np.float32(0.25)).all()
    assert (ctx.read_stencil() == 9).all()


def test_conditional_render_on_occluded_query_result():
    """The classic use: draw an occluder, query a box behind it, skip the detail draw."""
    ctx = ctx8()
    ctx.depth_test = True
    ctx.draw(quad(ctx, -0.5), color=(1, 0, 0, 1))  # occluder
    box = ctx.query("any_samples_passed")
    ctx.color_mask = (False,) * 4
    ctx.depth_mask = False
    with box:
        ctx.draw(pixel_rect(ctx, 2, 2, 3, 3, z=0.5))
    ctx.color_mask = (True,) * 4
    ctx.depth_mask = True
    with ctx.conditional_render(box):
        ctx.depth_func = "always"
        ctx.draw(pixel_rect(ctx, 2, 2, 3, 3, z=0.5), color=(0, 1, 0, 1))
    assert box.result is False
    assert (ctx.read_color()[..., 1] == 0).all()


def test_nested_conditional_render():
    ctx = ctx8()
    q = _ended_query(ctx, "samples_passed", 1)
    with ctx.conditional_render(q):
        with pytest.raises(GLError, match="already active") as e, ctx.conditional_render(q):
            pass
        assert e.value.name == "INVALID_OPERATION"
        ctx.draw(quad(ctx))  # the outer conditional render is still on, and passes
    assert (ctx.read_color()[..., 0] == 255).all()


def test_conditional_render_on_never_begun_query():
    ctx = ctx8()
    with pytest.raises(GLError) as e, ctx.conditional_render(ctx.query()):
        pass
    assert e.value.name == "INVALID_VALUE"


def test_conditional_render_on_active_query():
    ctx = ctx8()
    q = ctx.query()
    q.begin()
    with pytest.raises(GLError) as e, ctx.conditional_render(q):
        pass
    assert e.value.name == "INVALID_OPERATION"
    q.end()


def test_begin_query_used_by_active_conditional_render():
    ctx = ctx8()
    q = _ended_query(ctx, "samples_passed", 2)
    with ctx.conditional_render(q):
        with pytest.raises(GLError) as e:
            q.begin()
        assert e.value.name == "INVALID_OPERATION"
    assert q.result == 2


def test_conditional_render_unknown_mode():
    ctx = ctx8()
    q = _ended_query(ctx, "samples_passed", 1)
    with pytest.raises(ValueError, match="mode"), ctx.conditional_render(q, "by_region"):
        pass


def test_conditional_render_ends_on_exception():
    ctx = ctx8()
    q = _ended_query(ctx, "samples_passed", 0)
    with pytest.raises(KeyError), ctx.conditional_render(q):
        raise KeyError("x")
    ctx.draw(quad(ctx))  # no longer discarded
    assert (ctx.read_color()[..., 0] == 255).all()
    with ctx.conditional_render(q):  # and a new one may begin
        pass


# ---------------------------------------------------------------------------------------
# recorded fragments
def test_record_fragments_image():
    ctx = ctx8()
    q = ctx.query(record=True)
    with q:
        ctx.draw(pixel_rect(ctx, 1, 2, 3, 2))
        ctx.draw(pixel_rect(ctx, 2, 3, 3, 3))  # overlaps: no depth test, counted twice
    f = q.fragments
    assert f.shape == (H, W) and f.dtype == np.uint32
    want = np.zeros((H, W), np.uint32)
    want[2:4, 1:4] += 1
    want[3:6, 2:5] += 1
    np.testing.assert_array_equal(f, want)
    assert int(f.sum()) == q.result == 15
    assert f[3, 2] == 2 and f[2, 1] == 1 and f[0, 0] == 0  # rows are bottom-up


def test_record_fragments_only_those_that_pass():
    ctx = ctx8()
    ctx.depth_test = True
    ctx.draw(pixel_rect(ctx, 0, 0, 4, 8, z=-0.5))
    ctx.depth_mask = False
    for target in QUERY_TARGETS:
        q = ctx.query(target, record=True)
        with q:
            ctx.draw(quad(ctx, 0.0))
        want = np.zeros((H, W), np.uint32)
        want[:, 4:] = 1
        np.testing.assert_array_equal(q.fragments, want)
    assert q.result is True


def test_fragments_without_record():
    ctx = ctx8()
    q = ctx.query()
    with q:
        ctx.draw(quad(ctx))
    with pytest.raises(ValueError, match="record=True"):
        q.fragments  # noqa: B018


def test_query_unknown_target():
    with pytest.raises(ValueError, match="unknown query target 'time_elapsed'"):
        ctx8().query("time_elapsed")


# ---------------------------------------------------------------------------------------
# the query log
def _logged_run(ctx, far: float = 0.5) -> None:
    ctx.depth_test = True
    occluder = pixel_rect(ctx, 0, 0, 4, 8, z=0.0, name="occluder")
    probe = quad(ctx, far, name="probe")
    q1 = ctx.query("samples_passed")
    with q1:
        ctx.draw(occluder)
        ctx.depth_mask = False
        ctx.draw(probe)
    q2 = ctx.query("any_samples_passed")
    ctx.stencil_test = True
    ctx.stencil_func("<=", 3, 0x0F, face="back")
    with q2:
        ctx.draw(probe)
    q3 = ctx.query("any_samples_passed_conservative")
    with q3:
        pass


def test_query_log_entries():
    ctx = ctx8(log_queries=True)
    ctx.draw(quad(ctx))  # not inside a query: not logged
    _logged_run(ctx)
    log = ctx.query_log
    assert len(log) == 3
    e0, e1, e2 = log[0], log[1], log[2]
    assert (e0["index"], e0["target"], e0["result"]) == (0, "samples_passed", 32 + 32)
    # the probe (window depth 0.75) passes only right of the occluder (0.5); the first
    # quad, drawn with the depth test off, left depth 1.0 there
    assert [d["mesh"] for d in e0["draws"]] == ["occluder", "probe"]
    assert [d["triangles"] for d in e0["draws"]] == [2, 2]
    assert [d["passed"] for d in e0["draws"]] == [32, 32]
    s0, s1 = e0["draws"][0]["state"], e0["draws"][1]["state"]
    assert s0["depth_test"] is True and s0["depth_mask"] is True
    assert s1["depth_mask"] is False and s1["depth_func"] == "<"
    assert s0["viewport"] == [0, 0, W, H] and s0["scissor"] is None
    assert s0["color_mask"] == [True, True, True, True]
    assert s0["stencil_front"]["func"] == "always" and s0["cull_face"] is None
    assert (e1["index"], e1["target"], e1["result"]) == (1, "any_samples_passed", True)
    st = e1["draws"][0]["state"]
    assert st["stencil_test"] is True
    assert st["stencil_back"] == {"func": "<=", "ref": 3, "mask": 0x0F, "write_mask": 0xFF,
                                  "sfail": "keep", "dpfail": "keep", "dppass": "keep"}
    assert st["stencil_front"]["func"] == "always"
    assert (e2["target"], e2["result"], e2["draws"]) == (
        "any_samples_passed_conservative", False, [])
    json.dumps(log.entries)  # plain values only


def test_query_log_off_by_default():
    ctx = ctx8()
    _logged_run(ctx)
    assert len(ctx.query_log) == 0


def test_query_log_save_load_json_and_csv(tmp_path):
    ctx = ctx8(log_queries=True)
    _logged_run(ctx)
    log = ctx.query_log
    p = log.save(tmp_path / "log.json")
    assert p == tmp_path / "log.json"
    back = QueryLog.load(p)
    assert back.entries == log.entries
    assert back.diff(log) is None
    assert json.loads(p.read_text()) == log.entries

    c = log.save(tmp_path / "log.CSV")
    rows = list(csv.reader(io.StringIO(c.read_text())))
    assert rows[0] == ["query", "target", "result", "draw", "mesh", "triangles", "passed",
                       "state"]
    body = rows[1:]
    assert len(body) == 2 + 1 + 1  # one row per draw; a query without draws gets one row
    assert body[0][:7] == ["0", "samples_passed", "64", "0", "occluder", "2", "32"]
    assert body[1][:7] == ["0", "samples_passed", "64", "1", "probe", "2", "32"]
    assert body[2][:7] == ["1", "any_samples_passed", "true", "0", "probe", "2", "32"]
    assert body[3][:3] == ["2", "any_samples_passed_conservative", "false"]
    assert body[3][4] == "" and json.loads(body[3][7]) == {}
    assert json.loads(body[1][7]) == log[0]["draws"][1]["state"]


def test_query_log_load_rejects_non_log(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("not json {")
    with pytest.raises(ValueError, match="not a softocc query log"):
        QueryLog.load(p)
    with pytest.raises(ValueError, match="not a softocc query log"):
        QueryLog.load(tmp_path / "missing.json")


def test_query_log_diff():
    runs = []
    for far in (0.5, 0.5, -0.5):
        ctx = ctx8(log_queries=True)
        _logged_run(ctx, far=far)
        runs.append(ctx.query_log)
    assert runs[0].diff(runs[1]) is None
    d = runs[0].diff(runs[2])
    # the probe in front of the occluder passes everywhere: entry 0 differs first
    assert d["index"] == 0
    assert d["ours"]["result"] == 64 and d["theirs"]["result"] == 64 + 32
    assert d["ours"] == runs[0][0] and d["theirs"] == runs[2][0]

    # differing only in a later entry, or in length
    later = QueryLog([dict(e) for e in runs[0].entries])
    later.entries[2] = dict(later.entries[2], result=True)
    assert runs[0].diff(later)["index"] == 2
    shorter = QueryLog(runs[0].entries[:2])
    d = runs[0].diff(shorter)
    assert d["index"] == 2 and d["theirs"] is None and d["ours"] == runs[0][2]
    assert shorter.diff(runs[0])["ours"] is None
