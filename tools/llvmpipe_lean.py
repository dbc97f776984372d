"""The lean raw-GL baseline of the per-vertex queries: plain moderngl, no softocc adapter.

    python tools/llvmpipe_lean.py [--scene scenes/boxes.toml] [--resolution 32]
                                  [--deferred] [--npz out.npz]

Per job of softocc's ``hq`` pass (the same jobs, matrices, meshes, horizon quads and
occluder culls, captured from a ``softocc.sample`` run on the software backend) it issues
what the algorithm needs and nothing else: a depth clear, the horizon quad into depth
where the job has one, the light in a GL_SAMPLES_PASSED query, the occluders that reach
the frustum into depth, the light again in a second query (only where an occluder was
drawn: otherwise the occluded count is the unoccluded one, as softocc does), and both
counts read back at once (``--deferred``: all read after the last job instead).  The
counts are checked equal to softocc's; the time is the GL loop's alone (the captured
jobs and culls are prepared before it), per sampled vertex.  ``tools/bench.py`` runs it
in a subprocess per LP_NUM_THREADS value (llvmpipe reads it when it loads).

Prints one JSON line: seconds, vertices, jobs, queries, counts identical, renderer.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

VERTEX = """#version 330
uniform mat4 mvp;
in vec4 p;
void main() { gl_Position = mvp * p; }
"""
FRAGMENT = """#version 330
void main() {}
"""


def capture_hq(scene_path: str, resolution: int) -> tuple[list[dict], Any]:
    """Run ``sample(hq, resolution)`` on the software backend and keep each batch that
    ``run_pass`` runs, as the draws it records (read at the batch API, so the capture
    does not depend on how the stages build them): per batch the per-job float32
    matrices, the horizon draw, the light draws of the first query (mesh, cull face,
    enabled), the occluder draws (mesh, enabled) and softocc's counts.  Returns
    (calls, the SampleResult)."""
    import softocc
    from softocc.pipeline.batch import Batch
    from softocc.sampling import sample
    from softocc.stages import vertex as vx

    calls: list[dict] = []
    original_pass, original_draw, original_count = vx.run_pass, Batch.draw, vx._count_lights
    phase: dict[int, int] = {}  # per batch: 0 horizon, 1 first query, 2 occluders, 3 second

    def seen(b) -> None:  # noqa: ANN001 - a batch: its record, made at its first call
        if id(b) not in phase:
            phase[id(b)] = 0
            calls.append({"jobs": b.jobs, "horizon": None, "lights": [], "occluders": [],
                          "mvps": None})

    def draw(b, mesh, mvp=None, color=(1, 1, 1, 1), colors=None, enabled=None):  # noqa: ANN001, ANN202
        seen(b)
        call, k = calls[-1], phase[id(b)]
        on = (np.ones(b.jobs, bool) if enabled is None else np.asarray(enabled, bool)).copy()
        if k == 0:
            call["horizon"] = (mesh, np.asarray(mvp, np.float32), on)
        elif k == 1:
            call["mvps"] = np.asarray(mvp, np.float32)
            call["lights"].append((mesh, b.cull_face, on))
        elif k == 2:
            call["occluders"].append((mesh, on))
        return original_draw(b, mesh, mvp, color, colors, enabled)

    def count(b, *args, **kw):  # noqa: ANN001, ANN202
        seen(b)
        phase[id(b)] += 1  # into the first or the second query
        q = original_count(b, *args, **kw)
        phase[id(b)] += 1  # out of it
        return q

    def run_pass(*args, **kw):  # noqa: ANN202
        first = len(calls)
        r = original_pass(*args, **kw)
        j0 = 0
        for call in calls[first:]:
            j1 = j0 + call["jobs"]
            call["unoccluded"] = r.unoccluded[j0:j1, 0].copy()  # hq: one group per job
            call["occluded"] = r.occluded[j0:j1, 0].copy()
            j0 = j1
        return r

    vx.run_pass, Batch.draw, vx._count_lights = run_pass, draw, count
    try:
        result = sample(softocc.load_scene(scene_path), method="hq", resolution=resolution)
    finally:
        vx.run_pass, Batch.draw, vx._count_lights = original_pass, original_draw, original_count
    return [c for c in calls if c["mvps"] is not None], result


class Lean:
    """A moderngl context with a DEPTH32F_STENCIL8 framebuffer of ``size`` (the
    adapter's depth format, so the depth tests round alike) and one program."""

    def __init__(self, size: int) -> None:
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        import moderngl
        from OpenGL import GL

        self.mgl = moderngl
        self.ctx = moderngl.create_context(standalone=True, backend="egl")
        self.renderer = self.ctx.info["GL_RENDERER"]
        self.fbo = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer((size, size), 4, dtype="f1")])
        rb = int(np.atleast_1d(GL.glGenRenderbuffers(1))[0])
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH32F_STENCIL8, size, size)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo.glo)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT,
                                     GL.GL_RENDERBUFFER, rb)
        assert GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER) == GL.GL_FRAMEBUFFER_COMPLETE
        self.fbo.use()
        self.fbo.color_mask = (False, False, False, False)
        self.prog = self.ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        self.mvp = self.prog["mvp"]
        self.vaos: dict[int, Any] = {}
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.depth_func = "<"

    def vao(self, mesh: Any) -> Any:
        """The vertex array of a softocc mesh (its positions and triangles, as uploaded
        by the adapter)."""
        vao = self.vaos.get(mesh.id)
        if vao is None:
            vbo = self.ctx.buffer(np.ascontiguousarray(mesh.positions, np.float32).tobytes())
            ibo = self.ctx.buffer(mesh.triangles.astype(np.uint32).tobytes())
            vao = self.vaos[mesh.id] = self.ctx.vertex_array(
                self.prog, [(vbo, "4f", "p")], index_buffer=ibo, index_element_size=4)
        return vao


def run_lean(lean: Lean, call: dict, deferred: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """The GL loop over one captured pass: (unoccluded, occluded) counts per job and the
    number of queries issued."""
    ctx, fbo, mgl = lean.ctx, lean.fbo, lean.mgl
    mvp_write = lean.mvp.write
    J = len(call["mvps"])
    cols = [m.T.tobytes() for m in call["mvps"]]  # GLSL matrices are column-major
    lights = [(lean.vao(m), cull, on.tolist()) for m, cull, on in call["lights"]]
    occ = [(lean.vao(m), on.tolist()) for m, on in call["occluders"]]
    drawn = (np.any([on for _, on in call["occluders"]], axis=0) if call["occluders"]
             else np.zeros(J, bool)).tolist()
    hz_vao = hz_cols = hz_on = None
    if call["horizon"] is not None:
        mesh, quads, on = call["horizon"]
        hz_vao, hz_on = lean.vao(mesh), on.tolist()
        hz_cols = [m.T.tobytes() for m in quads]
    q1 = [ctx.query(samples=True) for _ in range(J if deferred else 1)]
    q2 = [ctx.query(samples=True) for _ in range(J if deferred else 1)]
    unocc = np.zeros(J, np.int64)
    occl = np.zeros(J, np.int64)
    queries = 0
    TRIANGLES, CULL_FACE = mgl.TRIANGLES, mgl.CULL_FACE

    def light_query(q: Any, j: int) -> None:  # job j's lights, counted by query q
        with q:
            for vao, cull, on in lights:
                if on[j]:
                    ctx.cull_face = cull
                    vao.render(TRIANGLES)

    t = time.perf_counter()
    for j in range(J):
        a, b = (q1[j], q2[j]) if deferred else (q1[0], q2[0])
        fbo.depth_mask = True
        fbo.clear(depth=1.0)
        if hz_vao is not None and hz_on[j]:
            ctx.disable(CULL_FACE)
            mvp_write(hz_cols[j])
            hz_vao.render(TRIANGLES)
        fbo.depth_mask = False
        mvp_write(cols[j])
        ctx.enable(CULL_FACE)
        light_query(a, j)
        queries += 1
        if drawn[j]:
            ctx.disable(CULL_FACE)
            fbo.depth_mask = True
            for vao, on in occ:
                if on[j]:
                    vao.render(TRIANGLES)
            fbo.depth_mask = False
            ctx.enable(CULL_FACE)
            light_query(b, j)
            queries += 1
        if not deferred:
            unocc[j] = a.samples
            occl[j] = b.samples if drawn[j] else unocc[j]
    if deferred:
        for j in range(J):
            unocc[j] = q1[j].samples
            occl[j] = q2[j].samples if drawn[j] else unocc[j]
    dt = time.perf_counter() - t
    call["seconds"] = dt
    return unocc, occl, queries


def main(argv: list[str] | None = None) -> None:
    """Capture the hq pass, run the lean loop (one warm-up, then timed) and print JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/boxes.toml")
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--deferred", action="store_true", help="read every count at the end")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (median)")
    args = ap.parse_args(argv)
    calls, result = capture_hq(args.scene, args.resolution)
    lean = Lean(args.resolution)
    same = True
    times = []
    queries = 0
    for rep in range(args.repeat + 1):
        total, queries = 0.0, 0
        for call in calls:
            unocc, occl, nq = run_lean(lean, call, args.deferred)
            total += call["seconds"]
            queries += nq
            same &= bool(np.array_equal(unocc, call["unoccluded"])
                         and np.array_equal(occl, call["occluded"]))
        if rep:
            times.append(total)
    print(json.dumps({"seconds": float(np.median(times)), "vertices": int(result.sampled.sum()),
                      "jobs": int(sum(len(c["mvps"]) for c in calls)), "queries": queries,
                      "same": same, "renderer": lean.renderer,
                      "deferred": args.deferred}))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
