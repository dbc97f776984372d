"""Bit-identical results whatever the thread count: a fixed random scene (immediate draws
with depth and stencil, and a 500-job batch) run in fresh processes with
NUMBA_NUM_THREADS=1 and =2 (twice) gives the same hashes of every buffer and result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCENE = r'''
import hashlib

import numba
import numpy as np

import softocc
from softocc.pipeline.mesh import PARALLEL_TRIS


def digest(a) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(str((a.dtype.str, a.shape)).encode() + a.tobytes()).hexdigest()


def run() -> dict:
    rng = np.random.default_rng(20240531)
    W, H = 48, 40
    ctx = softocc.create_context(W, H)
    out = {"threads": numba.get_num_threads(), "results": []}

    # Immediate draws: several hundred random triangles, some crossing the clip volume.
    n = 900
    pos = np.c_[rng.uniform(-1.3, 1.3, (n, 3)), rng.uniform(0.6, 1.4, n)].astype(np.float32)
    pos[:, :3] *= pos[:, 3:]
    cols = rng.random((n, 4)).astype(np.float32)
    tris = rng.integers(0, n, (300, 3)).astype(np.int32)
    mesh = ctx.mesh(pos, tris, name="soup")
    ctx.clear(color=(0.1, 0.2, 0.3, 0.4), depth=1.0, stencil=0)
    ctx.depth_test = True
    ctx.stencil_test = True
    ctx.stencil_func("always", 0)
    ctx.stencil_op("keep", "incr_wrap", "incr", face="front")
    ctx.stencil_op("keep", "decr_wrap", "invert", face="back")
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(mesh, colors=cols)
    out["results"].append(q.result)
    out["fragments"] = digest(q.fragments)
    ctx.depth_func = ">="
    ctx.stencil_func("<", 2, 0x7F)
    ctx.depth_mask = False
    for target in softocc.QUERY_TARGETS:
        mvp = np.eye(4, dtype=np.float32)
        mvp[:3, :3] = rng.normal(size=(3, 3)) * 0.6
        mvp[:3, 3] = rng.normal(size=3) * 0.3
        q = ctx.query(target)
        with q:
            ctx.draw(mesh, mvp=mvp, color=rng.random(4))
        out["results"].append(q.result)
    ctx.depth_mask = True
    ctx.cull_face = "back"
    ctx.depth_func = "<"
    with ctx.conditional_render(q):
        ctx.draw(mesh, colors=cols[:, :3])
    for name, buf in (("color", ctx.read_color()), ("depth", ctx.read_depth()),
                      ("stencil", ctx.read_stencil())):
        out[name] = digest(buf)

    # A mesh big enough to be drawn on every thread (pipeline.mesh.PARALLEL_TRIS): at
    # NUMBA_NUM_THREADS=1 it is drawn serially, at 2 on two threads' stripes.
    big = ctx.mesh(pos, rng.integers(0, n, (PARALLEL_TRIS + 300, 3)), name="big")
    ctx.depth_mask = True
    ctx.depth_func = "<="
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(big, colors=cols)
    out["results"].append(q.result)
    out["big_fragments"] = digest(q.fragments)
    out["big_buffers"] = [digest(ctx.read_color()), digest(ctx.read_depth()),
                          digest(ctx.read_stencil())]

    # A batch of 500 jobs with per-job matrices and enables, on the framebuffer above.
    J = 500
    box = ctx.mesh(pos[:60], rng.integers(0, 60, (40, 3)), name="box")
    mvps = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    mvps[:, :3, :3] = rng.normal(size=(J, 3, 3)) * 0.7
    mvps[:, :3, 3] = rng.normal(size=(J, 3)) * 0.4
    mvps[:, 3, 3] = rng.uniform(0.7, 1.3, J)
    b = ctx.batch(J)
    b.cull_face = None
    b.clear(stencil=1)
    b.stencil_func("always", 0)
    b.draw(mesh, mvp=mvps, enabled=rng.random(J) < 0.8)
    qa = b.query("samples_passed", record=True)
    with qa:
        b.depth_mask = False
        b.stencil_func("==", 2)
        b.draw(box, mvp=mvps[::-1].copy())
    qb = b.query("any_samples_passed")
    with qb:
        b.draw(box, mvp=mvps, enabled=rng.random(J) < 0.5)
    with b.conditional_render(qb):
        b.clear(depth=0.5)
    qc = b.query("samples_passed")
    with qc:
        b.stencil_test = False
        b.draw(mesh, mvp=mvps)
    b.run()
    for k, qq in enumerate((qa, qb, qc)):
        out["results"].append(digest(qq.result))
        out[f"batch_sum{k}"] = int(np.asarray(qq.result, dtype=np.int64).sum())
    out["batch_fragments"] = digest(qa.fragments)
    # Item histograms of a batch: triangle ids in the colors, weighted per pixel.
    tri_pos = pos[tris].reshape(-1, 4)
    items = ctx.mesh(tri_pos, np.arange(len(tri_pos)).reshape(-1, 3), name="items")
    b = ctx.batch(J)
    b.clear(color=(0, 0, 0, 0), depth=1.0)
    b.draw(items, mvp=mvps, colors=softocc.item_colors(np.repeat(np.arange(1, 301), 3)))
    h = b.items(weights=rng.random((H, W)).astype(np.float32)).result
    out["items"] = [digest(h.offsets), digest(h.ids), digest(h.weights)]
    out["items_n"] = int(h.offsets[-1])
    out["after_batch"] = [digest(ctx.read_color()), digest(ctx.read_depth()),
                          digest(ctx.read_stencil())]
    out["results"] = [int(r) if isinstance(r, (bool, int)) else r for r in out["results"]]
    return out
'''


def _spawn(threads: int) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    code = SCENE + "\nimport json\nprint(json.dumps(run()))\n"
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_bit_identical_across_thread_counts_and_runs():
    procs = [(t, _spawn(t)) for t in (1, 2, 2)]
    outs = []
    for t, p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr
        out = json.loads(stdout.strip().splitlines()[-1])
        assert out.pop("threads") == t
        outs.append(out)
    # the scene is not trivial: fragments pass and fail in both parts
    first = outs[0]
    assert first["results"][0] > 0
    assert first["batch_sum0"] > 0 and first["batch_sum2"] > 0
    assert 0 < first["batch_sum1"] < 500
    assert first["items_n"] > 500
    assert outs[1] == outs[0], "NUMBA_NUM_THREADS=1 and =2 differ"
    assert outs[2] == outs[1], "two runs with NUMBA_NUM_THREADS=2 differ"

    # and the same in this process, whatever its thread count
    ns: dict = {}
    exec(compile(SCENE, "<scene>", "exec"), ns)
    here = ns["run"]()
    here.pop("threads")
    assert here == outs[0]
