"""Frame-loop figures for docs/animation.md: per frame, the time of ``Animator.step`` and of
a fresh ``sample()`` of the same frame, and the fraction of pairs recomputed, on
scenes/boxes.toml with (a) one box sliding across, (b) the light orbiting (every pair
changes: the bookkeeping's overhead).

    python tools/bench_animation.py [--frames 6] [--resolution 16]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from softocc.animate import Animator
from softocc.sampling import sample
from softocc.scene.animation import load_animated, scene_at

ROOT = Path(__file__).resolve().parents[1]

SLIDE = """
[[animation]]
target = "box3"
[[animation.key]]
frame = 0
[[animation.key]]
frame = {last}
translate = [2.5, 0, 0]
"""
ORBIT = """
[[animation]]
target = "light"
pivot = [0, 0, 0]
[[animation.key]]
frame = 0
[[animation.key]]
frame = {last}
rotate = [0, 0, 90]
"""


def bench(name: str, animation: str, frames: int, resolution: int) -> list[str]:
    """Markdown rows: frame, how, recomputed fraction, step s, fresh s, ratio."""
    text = (ROOT / "scenes/boxes.toml").read_text() + animation.format(last=frames - 1)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "anim.toml"
        p.write_text(text)
        animated = load_animated(p)
    sample(scene_at(animated, 0), resolution=resolution)  # compile / warm the kernels
    rows = []
    steps, fulls = [], []
    for f in Animator(animated, resolution=resolution).run(range(frames)):
        t = time.perf_counter()
        fresh = sample(scene_at(animated, f.frame), resolution=resolution)
        full = time.perf_counter() - t
        assert np.array_equal(f.result.counts, fresh.counts)
        share = f.recomputed / max(f.recomputed + f.reused, 1)
        rows.append(f"| {name} | {f.frame} | {f.how} | {share:.1%} | {f.seconds:.2f} | "
                    f"{full:.2f} | {f.seconds / full:.0%} |")
        if f.frame:
            steps.append(f.seconds)
            fulls.append(full)
    rows.append(f"| {name} | 1..{frames - 1} | mean | | {np.mean(steps):.2f} | "
                f"{np.mean(fulls):.2f} | {np.sum(steps) / np.sum(fulls):.0%} |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--resolution", type=int, default=16)
    a = ap.parse_args()
    print("| animation | frame | how | pairs recomputed | step s | fresh sample() s | "
          "step / fresh |")
    print("|---|---|---|---|---|---|---|")
    for name, anim in (("box3 slides", SLIDE), ("light orbits", ORBIT)):
        for row in bench(name, anim, a.frames, a.resolution):
            print(row, flush=True)


if __name__ == "__main__":
    main()
