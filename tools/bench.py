"""Speed against accuracy on a scene: softocc's methods and Embree shadow rays, one run.

    python tools/bench.py [--scene scenes/boxes.toml] [--out out/bench] [--quick]

For every method it measures wall time per sampled vertex and the mean error against a
high-sample ray-traced reference (softocc.reference, several passes), for two quantities:
the area-uniform visibility, and the irradiance (mean |E - E_ref| / mean E_ref).  Writes
``bench.csv``, ``bench.md`` (a markdown table) and ``bench.png`` (time per vertex against
error, log-log, the Pareto front marked) into ``--out``.  softocc's ``hq`` visibility is
the image-plane-weighted fraction (what a samples-passed count measures), so against the
area-uniform reference it stops improving at some R; its irradiance uses the analytic
unshadowed irradiance times that fraction (the ratio estimator).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import softocc
from softocc.reference import reference
from softocc.sampling import sample


def pareto(times: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both time and error, by time."""
    order = np.argsort(times)
    front, best = [], np.inf
    for i in order:
        if errors[i] < best:
            front.append(i)
            best = errors[i]
    return np.array(front, dtype=int)


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and write its CSV, markdown table and chart."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/boxes.toml")
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = softocc.load_scene(args.scene)

    rows = []
    base = sample(scene, method="hq", resolution=8)  # compiles, and fixes the vertex set
    sel = np.flatnonzero(base.sampled)
    pts, nrm = base.positions[sel], base.normals[sel]
    t = time.perf_counter()
    ref = reference(scene, pts, nrm, samples=1024 if args.quick else 4096, passes=4, seed=7)
    ref_time = time.perf_counter() - t
    e_ref = ref.irradiance[..., 0].sum(axis=1)
    lit = e_ref > 0

    def errors(vis: np.ndarray, irr: np.ndarray) -> tuple[float, float]:
        dv = np.abs(vis - ref.visibility)[lit].mean()
        de = np.abs(irr - e_ref)[lit].mean() / e_ref[lit].mean()
        return float(dv), float(de)

    settings = [("hq", r) for r in ((8, 32) if args.quick else (8, 16, 32, 64, 128))]
    settings += [("lq5", 32), ("lq", 256 if args.quick else 512)]
    for method, res in settings:
        sample(scene, method=method, resolution=res)  # warm
        t = time.perf_counter()
        r = sample(scene, method=method, resolution=res)
        dt = (time.perf_counter() - t) / len(sel)
        if method == "lq":
            vis = np.repeat(r.visibility[sel], ref.visibility.shape[1], axis=1)
        else:
            vis = r.visibility[sel]
        irr = r.irradiance[sel][..., 0].sum(axis=1)
        dv, de = errors(vis, irr)
        rows.append({"method": f"softocc {method} R={res}", "us_per_vertex": dt * 1e6,
                     "visibility_error": dv, "irradiance_error": de})
    for n in ((16, 64, 256) if args.quick else (16, 64, 256, 1024, 4096)):
        t = time.perf_counter()
        rr = reference(scene, pts, nrm, samples=n, passes=1, seed=11)
        dt = (time.perf_counter() - t) / len(sel)
        dv, de = errors(rr.visibility, rr.irradiance[..., 0].sum(axis=1))
        rows.append({"method": f"embree rays N={n}", "us_per_vertex": dt * 1e6,
                     "visibility_error": dv, "irradiance_error": de})

    with open(out / "bench.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"Scene `{args.scene}`: {len(sel)} vertices; reference: Embree, "
             f"{ref.samples} stratified samples x {ref.passes} passes ({ref_time:.1f} s), its "
             f"own visibility noise {ref.visibility_stderr[lit].mean():.1e}.", "",
             "| method | µs per vertex | visibility error | irradiance error |",
             "|---|---:|---:|---:|"]
    lines += [f"| {r['method']} | {r['us_per_vertex']:.1f} | {r['visibility_error']:.2e} | "
              f"{r['irradiance_error']:.2e} |" for r in rows]
    (out / "bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    times = np.array([r["us_per_vertex"] for r in rows])
    for ax, key, title in ((axes[0], "visibility_error", "area-uniform visibility"),
                           (axes[1], "irradiance_error", "irradiance (relative)")):
        err = np.array([r[key] for r in rows])
        for r, x, y in zip(rows, times, err, strict=True):
            ax.scatter(x, y, c="C0" if r["method"].startswith("softocc") else "C1")
            ax.annotate(r["method"].replace("softocc ", "").replace("embree rays ", ""),
                        (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        f = pareto(times, err)
        ax.plot(times[f], err[f], "k--", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per vertex (µs, this machine)")
        ax.set_ylabel("mean error")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.suptitle("softocc (blue) vs Embree shadow rays (orange)")
    fig.tight_layout()
    fig.savefig(out / "bench.png", dpi=110)
    print(f"wrote {out / 'bench.csv'}, {out / 'bench.md'}, {out / 'bench.png'}")


if __name__ == "__main__":
    main()
