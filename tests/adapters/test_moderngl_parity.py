"""Differential tests: seeded random command streams run on the soft and moderngl backends.

Every stream makes a random framebuffer, random meshes (perspective views with triangles
crossing the near plane, clip-space triangles with random w, slivers, huge and tiny
triangles, vertices exactly on pixel centres and edges, connected grids), then a random
mix of state changes (viewport offsets, scissor, every depth func, stencil funcs/ops/masks
per face, color and depth masks, culling), draws (flat or per-vertex colors), scissored
and masked clears, queries of all three targets (some recording fragments) and
conditional render.  Both backends must give the same query results, recorded fragments,
draw counts, color and stencil buffers, and depth buffers.

``SOFTOCC_STREAMS`` (default 500) sets the number of streams; ``SOFTOCC_STREAM_SEED`` the
first seed.  A failing stream is reported with its first divergent command.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

import softocc

from .gl_support import make_gl, renderer, require_gl

N_STREAMS = int(os.environ.get("SOFTOCC_STREAMS", "500"))
FIRST_SEED = int(os.environ.get("SOFTOCC_STREAM_SEED", "0"))
FUNCS = ["never", "<", "==", "<=", ">", "!=", ">=", "always"]
OPS = ["keep", "zero", "replace", "incr", "incr_wrap", "decr", "decr_wrap", "invert"]
FACES = ["front", "back", "front_and_back"]
TARGETS = list(softocc.QUERY_TARGETS)


@dataclass
class Stream:
    """A reproducible command stream: framebuffer size, meshes and commands."""

    seed: int
    width: int
    height: int
    meshes: list = field(default_factory=list)  # (positions, triangles, kind)
    ops: list = field(default_factory=list)
    features: set = field(default_factory=set)


# ---- generation ------------------------------------------------------------------------

def perspective(rng: np.random.Generator, aspect: float) -> np.ndarray:
    """A GL perspective projection times a random camera looking into [-2, 2]^3."""
    fov = rng.uniform(0.4, 2.2)
    near = float(rng.choice([0.05, 0.3, 1.0]))
    far = near * float(rng.choice([4.0, 30.0, 1000.0]))
    f = 1.0 / np.tan(fov / 2)
    proj = np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])
    # A random rotation (QR of a Gaussian matrix) and a camera at distance 0..5: close
    # cameras put triangles across the near plane and behind the eye.
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    view = np.eye(4)
    view[:3, :3] = q
    view[:3, 3] = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -rng.uniform(0.0, 5.0)]
    return (proj @ view).astype(np.float32)


def random_tris(rng: np.random.Generator, n_vertices: int, n: int) -> np.ndarray:
    return rng.integers(0, n_vertices, size=(n, 3)).astype(np.int32)


def gen_mesh(rng: np.random.Generator, s: Stream) -> tuple[np.ndarray, np.ndarray, str]:
    """One random mesh: (positions (N, 3|4), triangles, kind)."""
    kind = rng.choice(["persp", "clip", "grid", "sliver", "huge", "tiny", "strip",
                       "degenerate", "cloud"], p=[.17, .17, .13, .1, .1, .1, .11, .07, .05])
    if kind == "persp":
        pos = rng.uniform(-2, 2, (int(rng.integers(3, 12)), 3))
        tri = random_tris(rng, len(pos), int(rng.integers(1, 8)))
    elif kind == "clip":
        n = int(rng.integers(3, 10))
        w = 10.0 ** rng.uniform(-3, 0.7, n) * np.where(rng.random(n) < 0.1, -1, 1)
        xyz = rng.uniform(-1.4, 1.4, (n, 3)) * np.abs(w)[:, None]
        pos = np.concatenate([xyz, w[:, None]], axis=1)
        tri = random_tris(rng, n, int(rng.integers(1, 8)))
    elif kind == "grid":
        # Window positions exactly on pixel centres (i + 0.5) or edges (i) of a 32 x 32
        # viewport (drawn with a power-of-two viewport, so NDC -> window is exact).
        n = int(rng.integers(3, 9))
        half = rng.integers(0, 2, (n, 2)) * 0.5
        win = rng.integers(0, 33, (n, 2)) + half
        pos = np.concatenate([win / 16.0 - 1.0, rng.uniform(-0.9, 0.9, (n, 1))], axis=1)
        tri = random_tris(rng, n, int(rng.integers(1, 8)))
    elif kind == "sliver":
        a = rng.uniform(-1, 1, 2)
        b = rng.uniform(-1, 1, 2)
        t = rng.uniform(0, 1)
        c = a + t * (b - a) + rng.normal(0, 10.0 ** rng.uniform(-7, -2), 2)
        pts = np.array([a, b, c])
        pos = np.concatenate([pts, rng.uniform(-0.9, 0.9, (3, 1))], axis=1)
        tri = np.array([[0, 1, 2], [2, 1, 0]], dtype=np.int32)
    elif kind == "huge":
        pos = np.concatenate([rng.uniform(-1, 1, (3, 2)) * 10.0 ** rng.uniform(1, 5),
                              rng.uniform(-0.9, 0.9, (3, 1))], axis=1)
        tri = np.array([[0, 1, 2]], dtype=np.int32)
    elif kind == "tiny":
        c = rng.uniform(-1, 1, 2)
        pts = c + rng.uniform(-1, 1, (3, 2)) * 10.0 ** rng.uniform(-4, -1.3)
        pos = np.concatenate([pts, rng.uniform(-0.9, 0.9, (3, 1))], axis=1)
        tri = np.array([[0, 1, 2], [0, 2, 1]], dtype=np.int32)
    elif kind == "cloud":
        # Many overlapping triangles in one draw, some crossing the clip volume.
        n = int(rng.integers(20, 120))
        w = rng.uniform(0.3, 2.0, n)
        xyz = rng.uniform(-1.2, 1.2, (n, 3)) * w[:, None]
        pos = np.concatenate([xyz, w[:, None]], axis=1)
        tri = random_tris(rng, n, int(rng.integers(20, 150)))
    elif kind == "degenerate":
        # Zero-area triangles: repeated indices, collinear and coincident vertices.
        a, b = rng.uniform(-1, 1, (2, 2))
        pts = np.array([a, b, (a + b) / 2, a, 2 * b - a])
        pos = np.concatenate([pts, rng.uniform(-0.9, 0.9, (5, 1))], axis=1)
        tri = np.array([[0, 1, 2], [0, 0, 1], [0, 3, 1], [1, 1, 1], [0, 1, 4], [2, 4, 0]],
                       dtype=np.int32)
    else:
        # A connected, jittered grid of quads: shared edges must not double count.
        k = int(rng.integers(2, 5))
        g = np.linspace(-1.1, 1.1, k + 1)
        xx, yy = np.meshgrid(g, g)
        pts = np.stack([xx.ravel(), yy.ravel()], 1) + rng.normal(0, 0.05, ((k + 1) ** 2, 2))
        z = rng.uniform(-0.9, 0.9, (len(pts), 1))
        pos = np.concatenate([pts, z], axis=1)
        tri = []
        for i in range(k):
            for j in range(k):
                v = i * (k + 1) + j
                tri += [[v, v + 1, v + k + 2], [v, v + k + 2, v + k + 1]]
        tri = np.array(tri, dtype=np.int32)
    s.features.add(kind)
    return pos.astype(np.float32), tri, str(kind)


def gen_rect(rng: np.random.Generator, s: Stream, big: bool) -> tuple[int, int, int, int]:
    W, H = s.width, s.height
    if big:
        x = int(rng.integers(-W // 2, W // 2 + 1))
        y = int(rng.integers(-H // 2, H // 2 + 1))
        return x, y, int(rng.integers(1, 2 * W)), int(rng.integers(1, 2 * H))
    x = int(rng.integers(-4, W + 1))
    y = int(rng.integers(-4, H + 1))
    return x, y, int(rng.integers(0, W + 4)), int(rng.integers(0, H + 4))


def gen_state(rng: np.random.Generator, s: Stream) -> tuple:
    what = rng.choice(["viewport", "scissor", "color_mask", "depth_test", "depth_func",
                       "depth_mask", "stencil_test", "stencil_func", "stencil_op",
                       "stencil_mask", "cull_face", "front_face"],
                      p=[.1, .1, .06, .08, .14, .08, .08, .1, .1, .06, .06, .04])
    if what == "viewport":
        r = rng.random()
        if r < 0.3:
            return ("set", "viewport", (0, 0, s.width, s.height))
        s.features.add("viewport_offset")
        return ("set", "viewport", gen_rect(rng, s, big=True))
    if what == "scissor":
        if rng.random() < 0.35:
            return ("set", "scissor", None)
        s.features.add("scissor")
        return ("set", "scissor", gen_rect(rng, s, big=False))
    if what == "color_mask":
        return ("set", "color_mask", tuple(bool(b) for b in rng.random(4) < 0.6))
    if what == "depth_test":
        return ("set", "depth_test", bool(rng.random() < 0.8))
    if what == "depth_func":
        return ("set", "depth_func", str(rng.choice(FUNCS)))
    if what == "depth_mask":
        return ("set", "depth_mask", bool(rng.random() < 0.6))
    if what.startswith("stencil"):
        s.features.add("stencil")
    if what == "stencil_test":
        return ("set", "stencil_test", bool(rng.random() < 0.7))
    if what == "stencil_func":
        ref = int(rng.choice([0, 1, 2, 127, 255, 256, -1, int(rng.integers(0, 256))]))
        mask = int(rng.choice([0xFF, 0x0F, 0xF0, 1, 0x1FF, int(rng.integers(0, 256))]))
        return ("call", "stencil_func", (str(rng.choice(FUNCS)), ref, mask),
                {"face": str(rng.choice(FACES))})
    if what == "stencil_op":
        return ("call", "stencil_op", tuple(str(o) for o in rng.choice(OPS, 3)),
                {"face": str(rng.choice(FACES))})
    if what == "stencil_mask":
        return ("call", "stencil_mask", (int(rng.choice([0xFF, 0, 0x0F, 0x81,
                                                          int(rng.integers(0, 256))])),),
                {"face": str(rng.choice(FACES))})
    if what == "cull_face":
        s.features.add("cull")
        return ("set", "cull_face", rng.choice([None, "back", "front", "front_and_back"]))
    return ("set", "front_face", str(rng.choice(["ccw", "cw"])))


def gen_draw(rng: np.random.Generator, s: Stream, aspect: float, last: list) -> tuple:
    if last and rng.random() < 0.25:
        s.features.add("redraw")
        return last[-1]  # the same draw again: depth '==' and '<=' against itself
    m = int(rng.integers(0, len(s.meshes)))
    pos, _, kind = s.meshes[m]
    mvp = None
    if kind == "persp":
        mvp = perspective(rng, aspect)
    elif kind == "clip" and rng.random() < 0.3:
        mvp = (np.eye(4) + rng.normal(0, 0.2, (4, 4))).astype(np.float32)
    elif kind == "grid" and rng.random() < 0.5:
        mvp = np.eye(4, dtype=np.float32)
    colors = None
    if rng.random() < 0.3:
        s.features.add("vcol")
        colors = rng.uniform(-0.2, 1.2, (len(pos), int(rng.choice([3, 4])))).astype(np.float32)
    color = tuple(float(c) for c in rng.uniform(-0.1, 1.1, 4))
    op = ("draw", m, mvp, color, colors)
    if kind == "grid":
        # Power-of-two viewport so grid vertices land exactly on centres / edges.
        op = ("grid_draw", int(rng.integers(-8, s.width)), int(rng.integers(-8, s.height)), op)
    last.append(op)
    return op


def gen_clear(rng: np.random.Generator) -> tuple:
    kw: dict[str, Any] = {}
    if rng.random() < 0.6:
        kw["color"] = tuple(float(c) for c in rng.uniform(-0.2, 1.2, 4))
    if rng.random() < 0.6:
        kw["depth"] = float(rng.choice([0.0, 1.0, 0.5, float(rng.uniform(-0.2, 1.2))]))
    if rng.random() < 0.5:
        kw["stencil"] = int(rng.choice([0, 1, 255, 256, -1, int(rng.integers(0, 256))]))
    return ("clear", kw)


def gen_stream(seed: int) -> Stream:
    """Generate stream ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    big = rng.random() < 0.08  # some larger framebuffers: several llvmpipe 64x64 tiles
    hi = 300 if big else 65
    s = Stream(seed, int(rng.integers(8, hi)), int(rng.integers(8, hi)))
    aspect = s.width / s.height
    for _ in range(int(rng.integers(1, 5))):
        s.meshes.append(gen_mesh(rng, s))
    n_ops = int(rng.integers(8, 40))
    active = None  # index of the active query
    ended: list[int] = []
    n_queries = 0
    cond_left = 0
    cond_q = -1
    last: list = []
    ops = s.ops
    ops.append(("set", "depth_test", bool(rng.random() < 0.85)))
    for _ in range(n_ops):
        r = rng.random()
        if active is not None and r >= 0.6 and rng.random() < 0.5:
            r = rng.uniform(0.3, 0.6)  # inside a query: draw more often
        if cond_left:
            cond_left -= 1
            if cond_left == 0:
                ops.append(("cond_end",))
                cond_q = -1
        if r < 0.3:
            ops.append(gen_state(rng, s))
        elif r < 0.6:
            ops.append(gen_draw(rng, s, aspect, last))
        elif r < 0.68:
            s.features.add("clear")
            ops.append(gen_clear(rng))
        elif r < 0.9:
            if active is None:
                again = [q for q in ended if q != cond_q]
                if again and rng.random() < 0.2:
                    active = int(rng.choice(again))
                    ops.append(("rebegin", active))
                else:
                    target = str(rng.choice(TARGETS))
                    ops.append(("begin", target, bool(rng.random() < 0.3)))
                    active = n_queries
                    n_queries += 1
                s.features.add("query")
            else:
                ops.append(("end", active))
                if rng.random() < 0.3:
                    ops.append(("read", active))
                if active not in ended:
                    ended.append(active)
                active = None
        elif ended and not cond_left:
            qi = int(rng.choice(ended))
            if qi != active:
                ops.append(("cond_begin", qi))
                s.features.add("conditional")
                cond_q = qi
                cond_left = int(rng.integers(1, 5))
    if cond_left:
        ops.append(("cond_end",))
    if active is not None:
        ops.append(("end", active))
    return s


# ---- execution -------------------------------------------------------------------------

def play(ctx: softocc.BaseContext, s: Stream, upto: int | None = None) -> dict:
    """Run stream ``s`` (its first ``upto`` ops) on ``ctx``; return every observable."""
    meshes = [ctx.mesh(p, t, name=f"m{i}") for i, (p, t, _) in enumerate(s.meshes)]
    queries: list = []
    reads: list = []
    conds: list = []  # whether each conditional render passed
    cond = None
    ops = s.ops if upto is None else s.ops[:upto]
    for op in ops:
        kind = op[0]
        if kind == "set":
            setattr(ctx, op[1], op[2])
        elif kind == "call":
            getattr(ctx, op[1])(*op[2], **op[3])
        elif kind in ("draw", "grid_draw"):
            if kind == "grid_draw":
                saved = ctx.viewport
                ctx.viewport = (op[1], op[2], 32, 32)
                op = op[3]
            _, m, mvp, color, colors = op
            ctx.draw(meshes[m], mvp=mvp, color=color, colors=colors)
            if kind == "grid_draw":
                ctx.viewport = saved
        elif kind == "clear":
            ctx.clear(**op[1])
        elif kind == "begin":
            q = ctx.query(op[1], record=op[2])
            queries.append(q)
            q.begin()
        elif kind == "rebegin":
            queries[op[1]].begin()
        elif kind == "end":
            queries[op[1]].end()
        elif kind == "read":
            q = queries[op[1]]
            reads.append((op[1], q.result, q.fragments.copy() if q.record else None))
            assert q.available
        elif kind == "cond_begin":
            q = queries[op[1]]
            conds.append(bool(q.result))
            cond = ctx.conditional_render(q)
            cond.__enter__()
        elif kind == "cond_end":
            cond.__exit__(None, None, None)
            cond = None
    if cond is not None:
        cond.__exit__(None, None, None)
    for q in queries:
        if q.status == "active":
            q.end()
    return {
        "results": [q.result for q in queries],
        "draws": [q.draws for q in queries],
        "fragments": [q.fragments if q.record else None for q in queries],
        "reads": reads,
        "conds": conds,
        "color": ctx.read_color(),
        "depth": ctx.read_depth(),
        "stencil": ctx.read_stencil(),
    }


def run_both(s: Stream, upto: int | None = None) -> tuple[dict, dict]:
    soft = softocc.create_context(s.width, s.height)
    gl = make_gl(s.width, s.height)
    try:
        return play(soft, s, upto), play(gl, s, upto)
    finally:
        gl.release()


def compare(a: dict, b: dict) -> dict:
    """Mismatch summary of two runs (all zeros / None when identical)."""
    qdiff = [(i, x, y) for i, (x, y) in enumerate(zip(a["results"], b["results"],
                                                      strict=True)) if x != y]
    fdiff = sum(int(np.abs(x.astype(np.int64) - y.astype(np.int64)).sum())
                for x, y in zip(a["fragments"], b["fragments"], strict=True)
                if x is not None)
    rdiff = sum(1 for x, y in zip(a["reads"], b["reads"], strict=True)
                if x[1] != y[1] or (x[2] is not None and not np.array_equal(x[2], y[2])))
    dd = np.abs(a["depth"].astype(np.float64) - b["depth"].astype(np.float64))
    return {
        "queries": qdiff,
        "fragments": fdiff,
        "reads": rdiff,
        "draws": a["draws"] != b["draws"],
        "conds": a["conds"] != b["conds"],
        "color_px": int((a["color"] != b["color"]).any(axis=2).sum()),
        "stencil_px": int((a["stencil"] != b["stencil"]).sum()),
        "depth_px": int((a["depth"] != b["depth"]).sum()),
        "depth_max": float(dd.max()),
    }


def is_exact(d: dict, depth_bound: float = 0.0) -> bool:
    return (not d["queries"] and not d["fragments"] and not d["reads"] and not d["draws"]
            and not d["conds"] and not d["color_px"] and not d["stencil_px"]
            and d["depth_max"] <= depth_bound)


def first_divergence(s: Stream) -> tuple[int, Any, dict]:
    """The first op after which the two backends' observables differ (binary search)."""
    lo, hi = 0, len(s.ops)
    while lo < hi:
        mid = (lo + hi) // 2
        if is_exact(compare(*run_both(s, mid + 1))):
            lo = mid + 1
        else:
            hi = mid
    d = compare(*run_both(s, lo + 1)) if lo < len(s.ops) else {}
    return lo, s.ops[lo] if lo < len(s.ops) else None, d


# ---- tests -----------------------------------------------------------------------------

# Depth may differ by this much; 0 means bit-exact.  See DEPTH_NOTE.
DEPTH_BOUND = 0.0


def test_streams_identical() -> None:
    """N_STREAMS random streams: query results (counts and booleans), recorded fragments,
    draw counts, color, stencil and depth buffers all identical on both backends."""
    require_gl()
    totals = {"streams": 0, "query_results": 0, "nonzero_results": 0, "query_mismatch": 0,
              "query_count_diff": 0, "discarding_conds": 0, "frag_diff": 0,
              "color_px": 0, "stencil_px": 0, "depth_px": 0, "depth_max": 0.0, "pixels": 0}
    bad = []
    for seed in range(FIRST_SEED, FIRST_SEED + N_STREAMS):
        s = gen_stream(seed)
        a, b = run_both(s)
        d = compare(a, b)
        totals["streams"] += 1
        totals["query_results"] += len(a["results"])
        totals["nonzero_results"] += sum(1 for r in a["results"] if r)
        totals["discarding_conds"] += sum(1 for c in a["conds"] if not c)
        totals["query_mismatch"] += len(d["queries"])
        totals["query_count_diff"] += sum(abs(int(x) - int(y)) for _, x, y in d["queries"])
        totals["frag_diff"] += d["fragments"]
        for k in ("color_px", "stencil_px", "depth_px"):
            totals[k] += d[k]
        totals["pixels"] += s.width * s.height
        totals["depth_max"] = max(totals["depth_max"], d["depth_max"])
        if not is_exact(d, DEPTH_BOUND):
            bad.append((seed, d, sorted(s.features)))
    print(f"\nrenderer: {renderer()}\nstreams: {totals}")
    if bad:
        lines = []
        for seed, d, feats in bad[:5]:
            at, op, dd = first_divergence(gen_stream(seed))
            lines.append(f"seed {seed} {feats}: {d}\n    first divergence at op {at}: "
                         f"{_short(op)} -> {dd}")
        pytest.fail(f"{len(bad)} of {N_STREAMS} streams differ; totals {totals}\n"
                    + "\n".join(lines))


def _short(op: Any) -> str:
    text = repr(op)
    return text if len(text) < 300 else text[:300] + "..."


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_stream_reproducible_on_gl(seed: int) -> None:
    """The same stream twice on GL gives the same observables (no state leaks between
    contexts sharing one GL context)."""
    require_gl()
    s = gen_stream(seed)
    g1 = make_gl(s.width, s.height)
    g2 = make_gl(s.width, s.height)
    a = play(g1, s)
    b = play(g2, s)
    g1.release()
    g2.release()
    assert is_exact(compare(a, b))


# ---- one test per llvmpipe rule the streams depend on ----------------------------------
# Each isolates one rule, so a failure names its cause (and counts the differing pixels).

def _cells(rng: np.random.Generator, n_cells: int, cell: int, persp: bool) -> list:
    """Random triangles, one per cell x cell viewport, inside the clip volume."""
    out = []
    for _ in range(n_cells):
        w = rng.uniform(0.3, 4.0, 3) if persp else np.ones(3)
        xyz = np.concatenate([rng.uniform(-1, 1, (3, 2)), rng.uniform(-0.9, 0.9, (3, 1))],
                             axis=1) * w[:, None]
        out.append(np.concatenate([xyz, w[:, None]], axis=1).astype(np.float32))
    return out


def _draw_cells(ctx: softocc.BaseContext, tris: list, cell: int, colors: list | None) -> None:
    per_row = ctx.width // cell
    ctx.depth_test = True
    ctx.depth_func = "always"
    for i, p in enumerate(tris):
        ctx.viewport = ((i % per_row) * cell, (i // per_row) * cell, cell, cell)
        ctx.draw(ctx.mesh(p, [[0, 1, 2]]), colors=None if colors is None else colors[i])


def test_depth_plane_rule() -> None:
    """Fragment depth = fma(dzdy, y, fma(dzdx, x, a0)) at pixel indices, the plane set up
    from (v1, v0, v2) for counter-clockwise triangles: 1024 random perspective triangles
    give bit-identical depth buffers."""
    require_gl()
    rng = np.random.default_rng(11)
    tris = _cells(rng, 1024, 16, persp=True)
    out = []
    for ctx in (softocc.create_context(512, 512), make_gl(512, 512)):
        _draw_cells(ctx, tris, 16, None)
        out.append(ctx.read_depth())
    drawn = int((out[1] != 1.0).sum())
    bad = int((out[0] != out[1]).sum())
    assert bad == 0, f"{bad} of {drawn} fragments have a different depth"


def test_vertex_color_rule() -> None:
    """Perspective-correct colors = plane(c/w) * (1 / plane(1/w)) in float32 (same planes
    and evaluation as depth), then round-half-even(c * 255): bit-identical colors."""
    require_gl()
    rng = np.random.default_rng(12)
    tris = _cells(rng, 1024, 16, persp=True)
    colors = [rng.uniform(-0.2, 1.2, (3, 4)).astype(np.float32) for _ in tris]
    out = []
    for ctx in (softocc.create_context(512, 512), make_gl(512, 512)):
        _draw_cells(ctx, tris, 16, colors)
        out.append(ctx.read_color())
    bad = int((out[0] != out[1]).any(axis=2).sum())
    assert bad == 0, f"{bad} pixels have a different color"


@pytest.mark.parametrize("how", ["partial_scissor", "masked_stencil", "full_scissor",
                                 "unmasked_stencil"])
def test_depth_clear_rule(how: str) -> None:
    """Mesa clears depth with a quad (z = 2d - 1 in float32, back through the viewport)
    when the scissor box does not cover the framebuffer, or when stencil is cleared too
    with a write mask other than 0 and 0xFF; otherwise it stores float32(d)."""
    require_gl()
    rng = np.random.default_rng(13)
    values = np.concatenate([rng.uniform(0, 1, 200), rng.uniform(0, 0.01, 50)])
    bad = 0
    for v in values:
        out = []
        for ctx in (softocc.create_context(8, 8), make_gl(8, 8)):
            kw = {}
            if how == "partial_scissor":
                ctx.scissor = (1, 1, 5, 5)
            elif how == "full_scissor":
                ctx.scissor = (-1, 0, 20, 8)
            if how.endswith("stencil"):
                ctx.stencil_mask(0x0F if how == "masked_stencil" else 0xFF)
                kw["stencil"] = 7
            ctx.clear(depth=float(v), **kw)
            out.append(ctx.read_depth())
        bad += int((out[0] != out[1]).sum())
    assert bad == 0, f"{bad} pixels differ after {len(values)} depth clears ({how})"


def test_nan_depth_rule() -> None:
    """A sliver whose snapped (fixed-point) area is not 0 but whose float32 area is: its
    depth plane is NaN, and llvmpipe's clamp makes the fragment depth 1.0 (it passes
    'always' and '<=' against 1.0, and writes 1.0)."""
    require_gl()
    pos = np.array([[0.43986430764198303, -0.18327704071998596, -0.014892512001097202],
                    [0.6308882236480713, 0.1501074880361557, -0.22048518061637878],
                    [0.8219121098518372, 0.48349201679229736, 0.033243656158447266]],
                   dtype=np.float32)
    out = []
    for ctx in (softocc.create_context(34, 63), make_gl(34, 63)):
        ctx.clear(depth=0.5)
        ctx.depth_test = True
        ctx.depth_func = "always"
        q = ctx.query()
        with q:
            ctx.draw(ctx.mesh(pos, [[0, 1, 2]]))
        out.append((q.result, ctx.read_depth()))
    assert out[1][0] >= 1, "GL drew no fragment: the sliver no longer has a NaN plane"
    assert out[0][0] == out[1][0], f"passed fragments: soft {out[0][0]}, GL {out[1][0]}"
    assert np.array_equal(out[0][1], out[1][1])


@pytest.mark.parametrize("viewport", [(-40000, 0, 60000, 8), (0, 0, 20000, 20000),
                                      (-20000, -3, 40000, 14), (32767, 0, 30000, 8)])
def test_viewport_clamp_rule(viewport: tuple) -> None:
    """glViewport clamps width and height to GL_MAX_VIEWPORT_DIMS (16384 on llvmpipe) and
    x, y to GL_VIEWPORT_BOUNDS_RANGE ([-32768, 32767]); softocc accepts |values| up to
    65536, so the same draw must see the clamped viewport."""
    require_gl()
    out = []
    pos = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0]], dtype=np.float32)
    for ctx in (softocc.create_context(16, 8), make_gl(16, 8)):
        ctx.viewport = viewport
        q = ctx.query(record=True)
        with q:
            ctx.draw(ctx.mesh(pos, [[0, 1, 2]]))
        out.append(q.fragments)
    assert np.array_equal(out[0], out[1]), (
        f"viewport {viewport}: soft {int(out[0].sum())}, GL {int(out[1].sum())} fragments")


# ---- the same streams as batches -------------------------------------------------------

N_BATCH_STREAMS = max(1, N_STREAMS // 8)


def play_batch(ctx: softocc.BaseContext, s: Stream, jobs: int) -> dict:
    """Run stream ``s`` as one batch of ``jobs`` jobs: every draw with an mvp gets a
    per-job perturbed copy and a per-job ``enabled``; mid-stream reads are skipped."""
    rng = np.random.default_rng(s.seed + 99991)
    meshes = [ctx.mesh(p, t, name=f"m{i}") for i, (p, t, _) in enumerate(s.meshes)]
    ctx.depth_test = True
    ctx.draw(meshes[0], color=(0.1, 0.2, 0.3, 0.4))  # a parent framebuffer to start from
    before = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    b = ctx.batch(jobs)
    queries: list = []
    cond = None
    for op in s.ops:
        kind = op[0]
        if kind == "set":
            setattr(b, op[1], op[2])
        elif kind == "call":
            getattr(b, op[1])(*op[2], **op[3])
        elif kind in ("draw", "grid_draw"):
            saved = None
            if kind == "grid_draw":
                saved = b.viewport
                b.viewport = (op[1], op[2], 32, 32)
                op = op[3]
            _, m, mvp, color, colors = op
            enabled = rng.random(jobs) < 0.8
            if mvp is not None:
                mvp = (mvp[None] * (1 + rng.normal(0, 0.01, (jobs, 4, 4)))).astype(np.float32)
            b.draw(meshes[m], mvp=mvp, color=color, colors=colors, enabled=enabled)
            if saved is not None:
                b.viewport = saved
        elif kind == "clear":
            b.clear(**op[1])
        elif kind == "begin":
            q = b.query(op[1], record=op[2])
            queries.append(q)
            q.begin()
        elif kind == "rebegin":
            queries[op[1]].begin()
        elif kind == "end":
            queries[op[1]].end()
        elif kind == "cond_begin":
            cond = b.conditional_render(queries[op[1]])
            cond.__enter__()
        elif kind == "cond_end":
            cond.__exit__(None, None, None)
            cond = None
    if cond is not None:
        cond.__exit__(None, None, None)
    b.run()
    after = (ctx.read_color(), ctx.read_depth(), ctx.read_stencil())
    return {
        "results": [q.result for q in queries],
        "fragments": [q.fragments if q.record else None for q in queries],
        "unchanged": all(np.array_equal(x, y) for x, y in zip(before, after, strict=True)),
        "log": ctx.query_log.entries,
    }


def batch_streams(seeds: range | list[int], make_soft: Callable,
                  make_gl_ctx: Callable) -> tuple[list, int]:
    """Each seed's random stream recorded as a batch of 1 + seed % 5 jobs on the contexts
    ``make_soft(w, h)`` and ``make_gl_ctx(w, h)`` (both with query logs): the streams
    whose per-job results, fragments or logs differ, or whose framebuffer changed, and
    the number of per-job query results compared."""
    bad = []
    n_results = 0
    for seed in seeds:
        s = gen_stream(seed)
        jobs = 1 + seed % 5
        soft = make_soft(s.width, s.height)
        gl = make_gl_ctx(s.width, s.height)
        try:
            a, b = play_batch(soft, s, jobs), play_batch(gl, s, jobs)
        finally:
            gl.release()
        n_results += sum(np.size(r) for r in a["results"])
        same = (all(np.array_equal(x, y) for x, y in zip(a["results"], b["results"],
                                                         strict=True))
                and all(x is None or np.array_equal(x, y)
                        for x, y in zip(a["fragments"], b["fragments"], strict=True))
                and a["log"] == b["log"])
        if not (same and a["unchanged"] and b["unchanged"]):
            bad.append((seed, jobs, a["unchanged"], b["unchanged"], sorted(s.features)))
    return bad, n_results


def test_batch_streams_identical() -> None:
    """N_STREAMS / 8 random streams recorded as batches of 1..5 jobs (per-job mvp and
    enabled): per-job results and fragments identical; the framebuffer is unchanged."""
    require_gl()
    bad, n_results = batch_streams(
        range(FIRST_SEED, FIRST_SEED + N_BATCH_STREAMS),
        lambda w, h: softocc.create_context(w, h, log_queries=True),
        lambda w, h: make_gl(w, h, log_queries=True))
    print(f"\nbatch streams: {N_BATCH_STREAMS}, per-job query results: {n_results}")
    assert not bad, f"{len(bad)} batch streams differ: {bad[:5]}"
