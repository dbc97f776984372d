"""Cost of a synchronous occlusion-query readback on llvmpipe vs LP_NUM_THREADS.

llvmpipe reads LP_NUM_THREADS when its screen is created, so every setting runs in its own
subprocess (a fresh headless EGL context through softocc's moderngl backend).  Each sample
is the pattern of per-vertex visibility tests: begin query, draw a small mesh, end query,
read the result at once (the read waits for the rasterizer).  For comparison it also times
the same loop with the results read only at the end ("deferred"), and the soft backend.

    .venv/bin/python tools/llvmpipe_threads.py                 # default vs 0 (and 1)
    .venv/bin/python tools/llvmpipe_threads.py --threads default 0 1 2 4 --sizes 64 512
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

LIGHT_SCALE = float(os.environ.get("SOFTOCC_LIGHT_SCALE", "0.05"))


def _scene(ctx: object) -> tuple:
    """An occluder grid drawn once, and a small 'light' mesh to test against it."""
    rng = np.random.default_rng(0)
    occ = rng.uniform(-1, 1, (300, 3)).astype(np.float32)
    occ[:, 2] = rng.uniform(-0.5, 0.5, 300)
    occ_mesh = ctx.mesh(occ, np.arange(300, dtype=np.int32).reshape(100, 3), name="occ")
    light = np.array([[-1, -1, 0.0], [1, -1, 0.0], [0.0, 1, 0.0]],
                     dtype=np.float32) * np.float32([LIGHT_SCALE, LIGHT_SCALE, 1])
    light_mesh = ctx.mesh(light, [[0, 1, 2]], name="light")
    ctx.depth_test = True
    ctx.draw(occ_mesh)
    ctx.depth_mask = False
    ctx.color_mask = (False, False, False, False)
    mvps = []
    for _ in range(64):
        m = np.eye(4, dtype=np.float32)
        m[0, 3], m[1, 3] = rng.uniform(-0.9, 0.9, 2)
        mvps.append(m)
    return light_mesh, mvps


def measure_raw(size: int, iters: int) -> dict:
    """The same loop in bare moderngl + PyOpenGL (no softocc): the driver's share."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import moderngl
    from OpenGL import GL

    ctx = moderngl.create_context(standalone=True, backend="egl")
    fbo = ctx.simple_framebuffer((size, size))
    fbo.use()
    prog = ctx.program(vertex_shader="#version 330\nuniform mat4 mvp; in vec3 p;"
                       "void main() { gl_Position = mvp * vec4(p, 1.0); }",
                       fragment_shader="#version 330\nout vec4 o; void main() { o = vec4(1); }")
    tri = np.array([[-1, -1, 0.0], [1, -1, 0.0], [0.0, 1, 0.0]], "f4") * np.float32(
        [LIGHT_SCALE, LIGHT_SCALE, 1])
    vao = ctx.vertex_array(prog, [(ctx.buffer(tri.tobytes()), "3f", "p")])
    ids = [int(i) for i in np.atleast_1d(GL.glGenQueries(iters))]
    mvp = np.eye(4, dtype=np.float32).tobytes()

    def loop(read_each: bool) -> float:
        t = time.perf_counter()
        for qid in ids:
            GL.glBeginQuery(GL.GL_ANY_SAMPLES_PASSED, qid)
            prog["mvp"].write(mvp)
            vao.render()
            GL.glEndQuery(GL.GL_ANY_SAMPLES_PASSED)
            if read_each:
                GL.glGetQueryObjectuiv(qid, GL.GL_QUERY_RESULT)
        if not read_each:
            for qid in ids:
                GL.glGetQueryObjectuiv(qid, GL.GL_QUERY_RESULT)
        return (time.perf_counter() - t) / iters

    loop(True)
    loop(False)
    return {"renderer": ctx.info["GL_RENDERER"], "sync_s": min(loop(True) for _ in range(3)),
            "deferred_s": min(loop(False) for _ in range(3))}


def measure(backend: str, size: int, iters: int) -> dict:
    """Run in a worker: seconds per query for the sync and deferred patterns."""
    if backend == "raw":
        return measure_raw(size, iters)
    import softocc

    ctx = softocc.create_context(size, size, backend=backend)
    light, mvps = _scene(ctx)
    queries = [ctx.query("any_samples_passed") for _ in range(iters)]

    def sync() -> float:
        t = time.perf_counter()
        for i, q in enumerate(queries):
            with q:
                ctx.draw(light, mvp=mvps[i % len(mvps)])
            _ = q.result
        return (time.perf_counter() - t) / iters

    def deferred() -> float:
        t = time.perf_counter()
        for i, q in enumerate(queries):
            with q:
                ctx.draw(light, mvp=mvps[i % len(mvps)])
        for q in queries:
            _ = q.result
        return (time.perf_counter() - t) / iters

    sync()  # warm up (shader variants, numba)
    deferred()
    s = min(sync() for _ in range(3))
    d = min(deferred() for _ in range(3))
    return {"renderer": getattr(ctx, "renderer", "softocc soft"), "sync_s": s,
            "deferred_s": d}


def run_worker(threads: str, backend: str, size: int, iters: int) -> dict:
    """Measure in a subprocess with LP_NUM_THREADS set (or unset for 'default')."""
    env = dict(os.environ)
    env["SOFTOCC_LIGHT_SCALE"] = str(LIGHT_SCALE)
    env.pop("LP_NUM_THREADS", None)
    if threads != "default":
        env["LP_NUM_THREADS"] = threads
    cmd = [sys.executable, __file__, "--worker", backend, str(size), str(iters)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"worker failed ({threads}, {size}): {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """Print a table of per-query readback cost for each LP_NUM_THREADS setting."""
    global LIGHT_SCALE
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", nargs="+", default=["default", "0", "1"],
                   help="LP_NUM_THREADS values ('default' = unset)")
    p.add_argument("--sizes", nargs="+", type=int, default=[64, 512])
    p.add_argument("--iters", type=int, default=400)
    p.add_argument("--light-scale", type=float, default=LIGHT_SCALE,
                   help="half-size of the tested triangle in NDC (0.05: a few pixels; 1: "
                        "half the viewport)")
    p.add_argument("--no-soft", action="store_true", help="skip the soft backend row")
    # Rows: "moderngl" is softocc's adapter; "raw" the bare moderngl + PyOpenGL loop.
    p.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    LIGHT_SCALE = a.light_scale
    if a.worker:
        backend, size, iters = a.worker
        print(json.dumps(measure(backend, int(size), int(iters))))
        return 0
    print(f"CPUs: {os.cpu_count()}; {a.iters} queries per sample, best of 3; tested triangle "
          f"half-size {LIGHT_SCALE} NDC")
    print(f"{'backend':9} {'LP_NUM_THREADS':>14} {'size':>6} {'sync us/query':>14} "
          f"{'deferred us/query':>18}")
    renderer = None
    for size in a.sizes:
        for backend in ("moderngl", "raw"):
            for threads in a.threads:
                r = run_worker(threads, backend, size, a.iters)
                renderer = r["renderer"]
                print(f"{backend:9} {threads:>14} {size:>6} {r['sync_s'] * 1e6:14.1f} "
                      f"{r['deferred_s'] * 1e6:18.1f}")
        if not a.no_soft:
            r = run_worker("default", "soft", size, a.iters)
            print(f"{'soft':9} {'-':>14} {size:>6} {r['sync_s'] * 1e6:14.1f} "
                  f"{r['deferred_s'] * 1e6:18.1f}")
    print(f"GL renderer: {renderer}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
