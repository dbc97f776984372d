"""Bake real model files and measure them: time, vertices, accuracy against Embree rays.

    python tools/bake_models.py MODEL [MODEL ...] [--floor] [--resolution 32]
        [--estimator weighted_ratio] [--reference-vertices 3000] [--docs]

Each model is loaded as a user's ``softocc render MODEL`` loads it (its own up axis, its
lights or the default light, ``--floor``), baked in global mode (every vertex), timed
(median of ``--repeat`` runs after a warm-up, both cores), compared with the Embree
shadow-ray reference (``softocc.reference``) on a seeded random subset of the vertices,
and rendered from the default three-quarter camera.  ``--docs`` writes
``docs/models.md`` and one PNG per model to ``docs/``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from skimage.io import imsave

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench import Errors

import softocc
from softocc import shade
from softocc.reference import reference

DOCS = Path(__file__).resolve().parents[1] / "docs"


def bake(path: Path, args: argparse.Namespace) -> dict:
    """One model's row: counts, median bake seconds, errors; writes its picture."""
    scene = softocc.load_scene(path, floor=args.floor or None, default_camera=True)
    opts = {"method": "hq", "resolution": args.resolution, "estimator": args.estimator,
            "mode": "global"}
    result = softocc.sample(scene, **opts)  # warm-up (and the compile, on a first run)
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        result = softocc.sample(scene, **opts)
        times.append(time.perf_counter() - t)
    rows = np.flatnonzero(result.sampled)
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(rows, min(args.reference_vertices, len(rows)), replace=False))
    t = time.perf_counter()
    ref = reference(scene, result.positions[pick], result.normals[pick],
                    samples=args.reference_samples)
    ref_seconds = time.perf_counter() - t
    dv, de = Errors(ref, pick).of(result)
    image = shade.render(scene, result)
    out = (DOCS if args.docs else Path(".")) / f"model_{path.stem}.png"
    imsave(out, image, check_contrast=False)
    seconds = statistics.median(times)
    return {"model": path.name, "triangles": scene.triangle_count, "vertices": len(rows),
            "lights": len(scene.lights), "seconds": seconds,
            "us_per_vertex": seconds / len(rows) * 1e6, "visibility_error": dv,
            "irradiance_error": de, "reference_vertices": len(pick),
            "reference_seconds": ref_seconds, "ref_noise": float(
                (ref.irradiance_stderr[..., 0].sum(axis=1)).mean()
                / max(ref.irradiance[..., 0].sum(axis=1).mean(), 1e-300)),
            "image": out.name, "notes": scene.notes}


def table(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The Markdown table of ``rows``."""
    lines = [f"`hq`, R = {args.resolution}, estimator `{args.estimator}`, global mode (every "
             "vertex), both cores of the 2-core development machine; errors against Embree "
             f"shadow rays ({args.reference_samples} stratified samples x 4 passes) on a "
             "seeded random subset of the vertices.", "",
             "| model | triangles | vertices baked | bake s | µs / vertex | visibility error "
             "| irradiance error | reference noise |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['model']} | {r['triangles']:,} | {r['vertices']:,} | {r['seconds']:.2f} "
              f"| {r['us_per_vertex']:.1f} | {r['visibility_error']:.2e} | "
              f"{r['irradiance_error']:.2e} | {r['ref_noise']:.1e} |" for r in rows]
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", type=Path)
    ap.add_argument("--floor", action="store_true")
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--estimator", default="weighted_ratio")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reference-vertices", type=int, default=3000)
    ap.add_argument("--reference-samples", type=int, default=1024)
    ap.add_argument("--docs", action="store_true", help="write docs/models.md and pictures")
    args = ap.parse_args(argv)
    rows = [bake(p, args) for p in args.models]
    lines = table(rows, args)
    print("\n".join(lines))
    if args.docs:
        images = [f"![{r['model']}]({r['image']})" for r in rows]
        notes = [f"- {r['model']}: " + "; ".join(r["notes"]) for r in rows]
        (DOCS / "models.md").write_text("\n".join(
            ["# Baking real models", "", "Written by `tools/bake_models.py "
             + " ".join(a.name for a in args.models) + (" --floor" if args.floor else "")
             + " --docs`.", "", *lines, "", "What the loader assumed:", "", *notes, "",
             *images, ""]))


if __name__ == "__main__":
    main()
