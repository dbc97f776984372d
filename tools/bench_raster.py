"""Benchmark of the software pipeline: fill rate, small triangles, the per-vertex query
pattern (batched and plain API), and time to the first query in a new process.

    python tools/bench_raster.py [--repeat 7] [--markdown]

Prints one table of medians over ``--repeat`` runs, each after a warm-up (numba compiled).
Timings are wall-clock on whatever machine runs it; compare only within one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

import softocc


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` calls after one warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def fill_time(repeat: int, size: int, samples: int = 1) -> float:
    """Median seconds to clear and draw 16 full-screen depth-tested quads, each nearer
    than the last, on a ``samples``-sample framebuffer."""
    layers = 16
    ctx = softocc.create_context(size, size, samples=samples)
    ctx.depth_test = True
    ctx.color_mask = (False, False, False, False)
    quad = [[-1, -1], [1, -1], [1, 1], [-1, 1]]
    pos = np.array([[x, y, 0.9 - 1.6 * k / layers] for k in range(layers) for x, y in quad],
                   np.float32)
    tri = np.array([[4 * k, 4 * k + 1, 4 * k + 2] for k in range(layers)]
                   + [[4 * k, 4 * k + 2, 4 * k + 3] for k in range(layers)], np.int32)
    mesh = ctx.mesh(pos, tri)

    def run() -> None:
        ctx.clear(depth=1.0)
        ctx.draw(mesh)

    return median_time(run, repeat)


def bench_fill(repeat: int, size: int = 1024) -> tuple[str, float, str]:
    """Large depth-tested triangles: full-screen quads, each nearer than the last."""
    t = fill_time(repeat, size)
    return (f"large depth-tested triangles, {size}x{size} (1 core)", size * size * 16 / t / 1e6,
            "Mfragments/s")


def bench_fill_multisample(repeat: int, size: int = 512) -> list[tuple[str, float, str]]:
    """The fill benchmark at 4 samples per pixel, and its cost against 1 sample in the
    same run (target: at most 4x the single-sample time)."""
    t1 = fill_time(repeat, size)
    t4 = fill_time(repeat, size, samples=4)
    return [(f"large depth-tested triangles, {size}x{size}, 4x multisampled (1 core)",
             4 * size * size * 16 / t4 / 1e6, "Msamples/s"),
            (f"4x multisampled fill time / single-sample, {size}x{size}", t4 / t1, "ratio")]


def bench_small(repeat: int) -> tuple[str, float, str]:
    """Many ~10-pixel triangles scattered over a 512x512 framebuffer, depth tested."""
    size, n = 512, 200_000
    rng = np.random.default_rng(1)
    centre = rng.uniform(-0.95, 0.95, (n, 1, 2))
    # Right triangles of legs ~4.5 px (area ~10 px) in random orientation.
    leg = 4.5 * 2 / size
    ang = rng.uniform(0, 2 * np.pi, (n, 1))
    d1 = np.stack([np.cos(ang), np.sin(ang)], -1) * leg
    d2 = np.stack([-np.sin(ang), np.cos(ang)], -1) * leg
    xy = np.concatenate([centre, centre + d1, centre + d2], axis=1).reshape(-1, 2)
    z = np.repeat(rng.uniform(-0.9, 0.9, n), 3)[:, None]
    pos = np.hstack([xy, z]).astype(np.float32)
    rate = triangle_rate(size, pos, np.arange(3 * n).reshape(n, 3), repeat)
    return ("small depth-tested triangles (~10 px area, random scatter, 3 vertices each)",
            rate, "Mtriangles/s")


def triangle_rate(size: int, pos: np.ndarray, tris: np.ndarray, repeat: int) -> float:
    """Million triangles per second of a depth-tested draw of (pos, tris) inside a query
    on a size x size framebuffer cleared before each draw."""
    ctx = softocc.create_context(size, size)
    ctx.depth_test = True
    ctx.color_mask = (False, False, False, False)
    mesh = ctx.mesh(pos, tris)
    q = ctx.query()

    def run() -> None:
        ctx.clear(depth=1.0)
        with q:
            ctx.draw(mesh)

    return len(tris) / median_time(run, repeat) / 1e6


def bench_small_mesh(repeat: int) -> tuple[str, float, str]:
    """A tessellated surface of ~10-pixel triangles (a grid of 4.5-pixel cells over a
    512x512 framebuffer, shared vertices, mesh order), 8 layers front to back."""
    size, cells, layers = 512, 113, 8
    g = np.linspace(-1, 1, cells + 1)
    gx, gy = np.meshgrid(g, g)
    grid = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1)
    a, b = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel()
    c, d = grid[1:, :-1].ravel(), grid[1:, 1:].ravel()
    cell_tris = np.concatenate([np.c_[a, b, d], np.c_[a, d, c]])
    nv = grid.size
    pos = np.concatenate([np.c_[gx.ravel(), gy.ravel(), np.full(nv, 0.9 - 0.2 * k)]
                          for k in range(layers)]).astype(np.float32)
    tris = np.concatenate([cell_tris + k * nv for k in range(layers)]).astype(np.int32)
    return ("small depth-tested triangles (~10 px area, tessellated mesh)",
            triangle_rate(size, pos, tris, repeat), "Mtriangles/s")


def query_scene(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The per-vertex query pattern: 10 boxes (120 triangles) standing on a floor between
    the receiver points and a 2-triangle light 6 above."""
    rng = np.random.default_rng(seed)
    boxes = []
    tris = []
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    for b in range(10):
        lo = np.array([rng.uniform(-4, 3), rng.uniform(-4, 3), 0.0])
        hi = lo + np.array([rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2), rng.uniform(0.5, 2)])
        corners = np.array([[(lo, hi)[i >> 2 & 1][0], (lo, hi)[i >> 1 & 1][1],
                             (lo, hi)[i & 1][2]] for i in range(8)])
        tris.append(faces + 8 * b)
        boxes.append(corners)
    occ_pos = np.concatenate(boxes).astype(np.float32)
    occ_tri = np.concatenate(tris).astype(np.int32)
    light_pos = np.array([[-1, -1, 6], [1, -1, 6], [1, 1, 6], [-1, 1, 6]], np.float32)
    light_tri = np.array([[0, 2, 1], [0, 3, 2]], np.int32)
    return occ_pos, occ_tri, light_pos, light_tri, len(occ_tri)


def look_at_light(eyes: np.ndarray, target: np.ndarray, half_width: float) -> np.ndarray:
    """(J, 4, 4) perspective view-projections from each eye towards ``target``, fitted
    around a light of ``half_width`` (the seed's per-vertex frustum)."""
    mats = np.empty((len(eyes), 4, 4), np.float32)
    for j, eye in enumerate(eyes):
        f = target - eye
        dist = np.linalg.norm(f)
        f = f / dist
        up = np.array([1.0, 0, 0]) if abs(f[0]) < 0.9 else np.array([0, 1.0, 0])
        s = np.cross(f, up)
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = s, u, -f
        view[:3, 3] = -view[:3, :3] @ eye
        near, far = 0.01, dist + 2 * half_width
        t = 1.05 * half_width / dist
        proj = np.zeros((4, 4))
        proj[0, 0] = proj[1, 1] = 1 / t
        proj[2, 2] = -(far + near) / (far - near)
        proj[2, 3] = -2 * far * near / (far - near)
        proj[3, 2] = -1
        mats[j] = proj @ view
    return mats


def bench_queries(repeat: int, jobs: int = 2000) -> list[tuple[str, float, str]]:
    """Per-vertex queries at 32x32: clear, occluders, light query, readback."""
    occ_pos, occ_tri, light_pos, light_tri, n_occ = query_scene()
    rng = np.random.default_rng(5)
    eyes = np.column_stack([rng.uniform(-5, 5, jobs), rng.uniform(-5, 5, jobs),
                            np.full(jobs, 0.01)])
    mvps = look_at_light(eyes, np.array([0.0, 0, 6]), 1.0)
    ctx = softocc.create_context(32, 32)
    occ = ctx.mesh(occ_pos, occ_tri)
    light = ctx.mesh(light_pos, light_tri)
    ctx.depth_test = True
    ctx.color_mask = (False, False, False, False)

    def batched() -> np.ndarray:
        b = ctx.batch(jobs)
        b.depth_mask = True
        b.clear(depth=1.0)
        b.draw(occ, mvp=mvps)
        b.depth_mask = False
        q = b.query()
        with q:
            b.draw(light, mvp=mvps)
        return q.result

    plain_jobs = 300

    def plain() -> list[int]:
        out = []
        for j in range(plain_jobs):
            ctx.depth_mask = True
            ctx.clear(depth=1.0)
            ctx.draw(occ, mvp=mvps[j])
            ctx.depth_mask = False
            q = ctx.query()
            with q:
                ctx.draw(light, mvp=mvps[j])
            out.append(q.result)
        return out

    counts = batched()
    assert list(counts[:plain_jobs]) == plain(), "batched and plain results differ"
    tb = median_time(batched, repeat) / jobs
    tp = median_time(plain, repeat) / plain_jobs
    label = f"per-vertex query, 32x32, {n_occ} occluder tris"
    return [(label + ", batched", tb * 1e6, "us/query"),
            (label + ", plain API", tp * 1e6, "us/query")]


def bench_first_query() -> tuple[str, float, str]:
    """Wall time of a new process that imports softocc and reads one query (warm cache)."""
    code = ("import softocc; c = softocc.create_context(32, 32); "
            "m = c.mesh([[-1,-1,0],[1,-1,0],[-1,1,0]], [[0,1,2]]); q = c.query()\n"
            "with q: c.draw(m)\nassert q.result == 496")
    subprocess.run([sys.executable, "-c", code], check=True)  # warm the cache
    times = []
    for _ in range(3):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        times.append(time.perf_counter() - t)
    return "new process to first query result (warm cache)", statistics.median(times), "s"


def main(argv: list[str] | None = None) -> None:
    """Run every benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    import numba

    rows = [bench_fill(args.repeat, 256), bench_fill(args.repeat, 1024),
            *bench_fill_multisample(args.repeat), bench_small(args.repeat),
            bench_small_mesh(args.repeat), *bench_queries(args.repeat),
            bench_first_query()]
    print(f"softocc {softocc.__version__}, numba threads {numba.get_num_threads()}, "
          f"cpus {os.cpu_count()}")
    print("| benchmark | median | unit |\n|---|---:|---|")
    for name, value, unit in rows:
        print(f"| {name} | {value:.3g} | {unit} |")


if __name__ == "__main__":
    main()
