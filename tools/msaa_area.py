"""Area-light visibility with multisampled queries against a larger R: error vs time.

    python tools/msaa_area.py [scenes/boxes.toml] [--repeat 3]

``softocc.sample`` has no ``samples=`` option yet: this script runs it with every
context it makes created with ``samples=4`` (it wraps ``softocc.create_context``), on the
software backend, and compares the count visibility (method "hq") of R x R at 1x and 4x
and of 2R x 2R at 1x against a 1x reference at R = 256.  Times are medians of
``--repeat`` runs after a warm-up; compare them only within one run.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import numpy as np

import softocc


def run(scene: object, R: int, samples: int, repeat: int) -> tuple[np.ndarray, float]:
    """(visibility, median seconds) of sample(scene, method="hq", resolution=R) with
    every context at ``samples`` per pixel."""
    orig = softocc.create_context
    if samples > 1:
        softocc.create_context = functools.partial(orig, samples=samples)
    try:
        softocc.sample(scene, method="hq", resolution=R)  # warm-up: compiles
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            r = softocc.sample(scene, method="hq", resolution=R)
            times.append(time.perf_counter() - t)
        return r.visibility, statistics.median(times)
    finally:
        softocc.create_context = orig


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="scenes/boxes.toml")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    scene = softocc.load_scene(args.scene)
    ref, _ = run(scene, 256, 1, 1)
    print("| R | samples | median s | mean abs error vs 1x R=256 |\n|---:|---:|---:|---:|")
    for R, n in ((16, 1), (16, 4), (32, 1), (32, 4), (64, 1), (64, 4), (128, 1)):
        v, t = run(scene, R, n, args.repeat)
        m = np.isfinite(ref) & np.isfinite(v)
        print(f"| {R} | {n} | {t:.3f} | {np.abs(v[m] - ref[m]).mean():.2e} |")


if __name__ == "__main__":
    main()
