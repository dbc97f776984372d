"""How softocc's per-vertex sampling scales: time against receiver vertices, occluder
triangles, query resolution R and number of lights, with the fitted growth exponent of
each sweep.

    python tools/scaling.py [--out out/scaling] [--quick] [--docs]

Every point is the wall time of one ``softocc.sample(scene, method="hq")`` call (global
mode, the ratio estimator, R = 32 unless swept) after a warm-up call on the same scene,
on whatever machine runs it (both cores).  Scenes are built in code:

- vertices: a 10 x 10 floor grid of 1k ... 1M vertices under the benchmark scene's ten
  boxes and its 2 x 2 light (only the floor sampled);
- occluder triangles: the benchmark floor (4,225 vertices, the only receiver) under 16
  icospheres (radius 0.6, 4 x 4 grid at height 3) of 80 ... 81,920 triangles each (1.3k
  ... 1.3M occluder triangles in all);
- R: the benchmark scene at R = 8 ... 256;
- lights: the benchmark scene with 1 ... 16 lights of 0.5 x 0.5 on a 4 x 4 grid at
  height 6.

The exponent is the least-squares slope of log time against log size over the sweep
(and over its last two points, where fixed costs matter least).  Writes ``scaling.csv``
and ``scaling.md`` into ``--out``; ``--docs`` copies the table to ``docs/scaling.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

import softocc
from softocc.pipeline.batch import Batch
from softocc.sampling import sample
from softocc.scene.model import Light, Object, Scene
from softocc.scene.primitives import build

ROOT = Path(__file__).resolve().parents[1]


def _object(name: str, kind: str, **params: object) -> Object:
    return build(kind, **params).to_object(name)


def _light(name: str, size: float, center: tuple) -> Light:
    g = build("quad", size=[size, size], center=list(center), normal=[0, 0, -1])
    return Light(name, g.positions, g.triangles, intensity=10.0)


def boxes() -> Scene:
    """The benchmark scene, scenes/boxes.toml."""
    return softocc.load_scene(ROOT / "scenes" / "boxes.toml")


def floor_scene(n_vertices: int) -> Scene:
    """The benchmark boxes and light over a floor grid of about ``n_vertices`` vertices."""
    base = boxes()
    s = max(1, round(np.sqrt(n_vertices)) - 1)
    floor = _object("floor", "plane", size=[10, 10], subdivisions=s)
    return Scene((floor, *[o for o in base.objects if o.name != "floor"]), base.lights)


def canopy_scene(subdivisions: int) -> Scene:
    """The benchmark floor under 16 icospheres of 20 * 4**subdivisions triangles each."""
    base = boxes()
    floor = next(o for o in base.objects if o.name == "floor")
    balls = [_object(f"ball{i}{j}", "sphere", radius=0.6, subdivisions=subdivisions,
                     center=[-3.75 + 2.5 * i, -3.75 + 2.5 * j, 3.0])
             for i in range(4) for j in range(4)]
    return Scene((floor, *balls), base.lights)


def lights_scene(n: int) -> Scene:
    """The benchmark objects with ``n`` small lights on a 4 x 4 grid at height 6."""
    base = boxes()
    spots = [(-3 + 2 * (k % 4), -3 + 2 * (k // 4), 6.0) for k in range(n)]
    return Scene(base.objects, tuple(_light(f"light{k}", 0.5, c) for k, c in enumerate(spots)))


def measure(scene: Scene, resolution: int = 32, repeat: int = 1,
            receivers: list[str] | None = None) -> dict:
    """Median seconds of ``sample(scene, "hq", resolution, receivers=...)`` over
    ``repeat`` runs after a warm-up, with the scene's sizes and, of the last run, the
    draws the batch executor made and culled (``Batch.draw_stats``, summed)."""
    r = sample(scene, method="hq", resolution=resolution, receivers=receivers)
    times = []
    for _ in range(repeat):
        with _draw_stats() as draws:
            t = time.perf_counter()
            r = sample(scene, method="hq", resolution=resolution, receivers=receivers)
            times.append(time.perf_counter() - t)
    s = r.stats["5-7 per vertex"]
    return {"seconds": float(np.median(times)), "vertices": int(r.sampled.sum()),
            "triangles": scene.triangle_count, "lights": len(scene.lights),
            "jobs": s["jobs"], "queries": s["queries"], "occluder_draws": s["occluder_draws"],
            "draws_made": draws.get("drawn", 0),
            "draws_culled": sum(v for k, v in draws.items() if k != "drawn")}


@contextlib.contextmanager
def _draw_stats() -> Iterator[dict]:
    """Sum every batch's ``draw_stats`` (softocc.raster.cull's counters) run inside."""
    total: dict[str, int] = {}
    run = Batch.run

    def counted(self: Batch) -> None:
        ran = self._ran
        run(self)
        if not ran:
            for k, v in self.draw_stats.items():
                total[k] = total.get(k, 0) + v

    Batch.run = counted  # type: ignore[method-assign]
    try:
        yield total
    finally:
        Batch.run = run  # type: ignore[method-assign]


def exponent(sizes: list[float], seconds: list[float]) -> tuple[float, float]:
    """(slope of log seconds against log size over all points, over the last two)."""
    x, y = np.log(np.asarray(sizes, float)), np.log(np.asarray(seconds, float))
    overall = float(np.polyfit(x, y, 1)[0]) if len(x) >= 2 else float("nan")
    tail = float((y[-1] - y[-2]) / (x[-1] - x[-2])) if len(x) >= 2 else float("nan")
    return overall, tail


def sweeps(quick: bool) -> list[tuple[str, str, list]]:
    """(sweep name, size column, [(size, scene factory, resolution)])."""
    if quick:
        return [("vertices", "vertices", [(n, lambda n=n: floor_scene(n), 32)
                                          for n in (256, 1024)]),
                ("occluder triangles", "triangles", [(s, lambda s=s: canopy_scene(s), 32)
                                                     for s in (1, 2)]),
                ("R", "R", [(r, boxes, r) for r in (8, 16)]),
                ("lights", "lights", [(n, lambda n=n: lights_scene(n), 32) for n in (1, 2)])]
    return [("vertices", "vertices", [(n, lambda n=n: floor_scene(n), 32)
                                      for n in (1_000, 10_000, 100_000, 1_000_000)]),
            ("occluder triangles", "triangles", [(s, lambda s=s: canopy_scene(s), 32)
                                                 for s in (1, 2, 3, 4, 5, 6)]),
            ("R", "R", [(r, boxes, r) for r in (8, 16, 32, 64, 128, 256)]),
            ("lights", "lights", [(n, lambda n=n: lights_scene(n), 32)
                                  for n in (1, 2, 4, 8, 16)])]


def main(argv: list[str] | None = None) -> list[dict]:
    """Run every sweep; write the CSV and the markdown table; return the rows."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/scaling")
    ap.add_argument("--quick", action="store_true", help="two tiny points per sweep")
    ap.add_argument("--docs", action="store_true", help="copy scaling.md to docs/")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, lines = [], []
    for name, column, points in sweeps(args.quick):
        got = []
        for size, make, res in points:
            m = measure(make(), res, repeat=3 if not args.quick and size == points[0][0] else 1,
                        receivers=["floor"] if name in ("vertices", "occluder triangles")
                        else None)
            m["R"] = res
            got.append(m)
            rows.append({"sweep": name, **m})
            print(name, {k: m[k] for k in ("vertices", "triangles", "R", "lights", "seconds")},
                  flush=True)
        sizes = [g[column] for g in got]
        overall, tail = exponent(sizes, [g["seconds"] for g in got])
        lines += [f"### {name}: time ~ {column}^{overall:.2f} (last step {tail:.2f})", "",
                  "| vertices | occluder triangles | R | lights | jobs | occluder draws | "
                  "draws culled | seconds | µs per vertex |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        lines += [f"| {g['vertices']:,} | {g['triangles']:,} | {g['R']} | {g['lights']} | "
                  f"{g['jobs']:,} | {g['occluder_draws']:,} | {g['draws_culled']:,} | "
                  f"{g['seconds']:.3f} | "
                  f"{g['seconds'] / max(g['vertices'], 1) * 1e6:.1f} |" for g in got]
        lines.append("")
    with open(out / "scaling.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    text = ("# Scaling of `softocc.sample` (hq, ratio estimator, soft backend)\n\n"
            "Regenerate: `python tools/scaling.py --docs`. One run on the 2-core "
            "development machine; each point one call after a warm-up (the first point of "
            "a sweep: median of 3). Triangle counts include the receivers; the first two "
            "sweeps sample the floor only.\n\n"
            + "\n".join(lines))
    (out / "scaling.md").write_text(text)
    if args.docs:
        (ROOT / "docs").mkdir(exist_ok=True)
        shutil.copy(out / "scaling.md", ROOT / "docs" / "scaling.md")
    print(text)
    return rows


if __name__ == "__main__":
    main()
