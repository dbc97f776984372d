"""Speed against accuracy: softocc's methods, the same algorithm on llvmpipe through the
moderngl adapter, and Embree shadow rays, side by side in one process and one run.

    python tools/bench.py [--scene scenes/boxes.toml] [--out out/bench] [--quick] [--docs]
                          [--others] [--no-adapter]

On the main scene (default the plane-and-boxes benchmark) every method is timed (wall
time of a whole ``softocc.sample`` call per sampled vertex, median of ``--repeat`` runs
after a warm-up) and compared with a high-sample ray-traced reference
(``softocc.reference``, several passes, both cores) for two quantities: the area-uniform
visibility, and the irradiance (mean |E - E_ref| / mean E_ref).  softocc's ``visibility``
is the image-plane-weighted visible fraction (what a samples-passed count measures) for
every estimator, so against the area-uniform reference it stops improving at some R.

Rows: softocc ``hq`` at R = 8 ... 128 with the ``ratio``, ``weighted`` and
``weighted_ratio`` estimators, ``lq``, ``lq5``, ``resolution="auto"`` at several
tolerances; the adapter on llvmpipe (``hq`` R = 32, in subprocesses with llvmpipe's default
threads and with ``LP_NUM_THREADS=0``; their counts are checked equal to softocc's) and
the lean raw-GL loop of the same queries beside it (``tools/llvmpipe_lean.py``: plain
moderngl, counts read per vertex, and all at the end);
Embree rays with N = 16 ... 4096 per vertex (both cores).  ``--others`` adds a smaller
table for every other scene in ``scenes/`` (errors on at most 3,000 vertices).

Writes ``bench.csv``, ``bench.md`` (tables, the targets) and ``bench.png`` (time per
vertex against error, log-log, Pareto fronts marked, fixed R joined per estimator,
``resolution="auto"`` starred) into ``--out``; ``--docs`` also copies the table and chart
to ``docs/``.

``--auto`` instead calibrates ``resolution="auto"`` on every scene in ``scenes/`` (and the
``--holdout`` scenes, measured but not fitted): per estimator, class (the pilot run's
penumbra or clean jobs) and level the error per unit of unshadowed irradiance against a
converged run (``weighted_ratio`` at R = 1024, noise-free, unbiased; scenes of more than
20,000 vertices are not fitted), their largest over the fitted scenes (the
``softocc.auto.AUTO_MODEL`` it prints), and ``auto`` at three tolerances against the
reference and against the cheapest fixed R that meets each: ``auto.csv``, ``auto.md`` and
``auto.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numba
import numpy as np

import softocc
from softocc.auto import AUTO_LEVELS, AUTO_PILOT, auto_penumbra
from softocc.reference import reference
from softocc.sampling import sample

ROOT = Path(__file__).resolve().parents[1]
HQ_RS = (8, 16, 32, 64, 128)
ESTIMATORS = ("ratio", "weighted", "weighted_ratio")
TOLERANCES = (3e-3, 1e-3, 3e-4)
RAYS = (16, 64, 256, 1024, 4096)
AUTO_FIXED = (4, 8, 16, 32, 64, 128, 256)  # the fixed R that --auto compares auto with
TRUTH_R = 1024  # --auto's converged run
FIT_MAX_VERTICES = 20_000  # larger scenes are measured (fixed R <= 64) but not fitted


def pareto(times: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both time and error, by time."""
    order = np.argsort(times)
    front, best = [], np.inf
    for i in order:
        if errors[i] < best:
            front.append(i)
            best = errors[i]
    return np.array(front, dtype=int)


def time_at(times: np.ndarray, errors: np.ndarray, target: float) -> float:
    """Time (same units as ``times``) the Pareto front of (times, errors) needs to reach
    mean error ``target``, interpolated log-log between the front's points; inf when no
    point reaches it."""
    f = pareto(times, errors)
    t, e = times[f], errors[f]
    if not len(e) or e.min() > target:
        return float("inf")
    if e[0] <= target:
        return float(t[0])
    k = int(np.argmax(e <= target))
    a = (np.log(target) - np.log(e[k - 1])) / (np.log(e[k]) - np.log(e[k - 1]))
    return float(np.exp(np.log(t[k - 1]) + a * (np.log(t[k]) - np.log(t[k - 1]))))


def fit_power(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares fit y = k x^-p in log-log; returns (k, p)."""
    slope, icpt = np.polyfit(np.log(x), np.log(y), 1)
    return float(np.exp(icpt)), float(-slope)


def softocc_configs(quick: bool) -> list[tuple[str, dict]]:
    """(label, sample() keyword arguments) of every softocc row."""
    rs = (8, 32) if quick else HQ_RS
    out = [(f"hq R={r} {est}", {"method": "hq", "resolution": r, "estimator": est})
           for est in ESTIMATORS for r in rs]
    out += [(f"lq5 R=32 {est}", {"method": "lq5", "resolution": 32, "estimator": est})
            for est in ("ratio", "weighted_ratio")]
    lq_r = 128 if quick else 512
    out += [(f"lq R={lq_r} {est}", {"method": "lq", "resolution": lq_r, "estimator": est})
            for est in ("ratio", "weighted_ratio")]
    for tol in (TOLERANCES[:1] if quick else TOLERANCES):
        out += [(f"hq auto tol={tol:g} {est}", {"method": "hq", "resolution": "auto",
                                                "tolerance": tol, "estimator": est})
                for est in ("ratio", "weighted_ratio")]
    return out


def timed(fn, repeat: int) -> tuple[float, object]:  # noqa: ANN001 - a callable
    """(median wall seconds over ``repeat`` calls after one warm-up, the last result)."""
    fn()
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


class Errors:
    """Mean errors against the reference at the sampled vertices ``rows``."""

    def __init__(self, ref, rows: np.ndarray) -> None:  # noqa: ANN001 - a Reference
        self.ref, self.rows = ref, rows
        self.e_ref = ref.irradiance[..., 0].sum(axis=1)
        self.lit = self.e_ref > 0

    def __call__(self, vis: np.ndarray, irr: np.ndarray) -> tuple[float, float]:
        if vis.shape[1] != self.ref.visibility.shape[1]:  # lq: one combined column
            vis = np.repeat(vis, self.ref.visibility.shape[1], axis=1)
        dv = np.abs(vis - self.ref.visibility)[self.lit].mean()
        de = np.abs(irr - self.e_ref)[self.lit].mean() / self.e_ref[self.lit].mean()
        return float(dv), float(de)

    def of(self, r) -> tuple[float, float]:  # noqa: ANN001 - a SampleResult
        return self(r.visibility[self.rows], r.irradiance[self.rows][..., 0].sum(axis=1))


def _gl_env(lp_threads: str | None) -> dict:
    """The environment of a GL worker process: it imports the softocc this process runs
    (not whichever one is installed), with LP_NUM_THREADS set or unset."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(softocc.__file__).resolve().parents[1]), env.get("PYTHONPATH", "")])
    env.pop("LP_NUM_THREADS", None)
    if lp_threads is not None:
        env["LP_NUM_THREADS"] = lp_threads
    return env


def adapter_run(scene_path: str, resolution: int, lp_threads: str | None,
                out: Path) -> dict:
    """Run ``hq`` at ``resolution`` through the moderngl adapter in a fresh process
    (LP_NUM_THREADS is read when llvmpipe loads); returns its time per vertex, counts
    file and renderer, or {"error": ...} when GL is unavailable."""
    env = _gl_env(lp_threads)
    npz = out / f"adapter_{lp_threads or 'default'}.npz"
    proc = subprocess.run([sys.executable, __file__, "--adapter-worker", scene_path,
                           str(resolution), str(npz)], env=env, capture_output=True,
                          text=True, check=False)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def lean_run(scene_path: str, resolution: int, lp_threads: str | None,
             deferred: bool) -> dict:
    """Run ``tools/llvmpipe_lean.py`` (the same queries in plain moderngl, no adapter) in
    a fresh process at ``lp_threads``; returns its JSON or {"error": ...}."""
    env = _gl_env(lp_threads)
    cmd = [sys.executable, str(ROOT / "tools" / "llvmpipe_lean.py"), "--scene", scene_path,
           "--resolution", str(resolution)] + (["--deferred"] if deferred else [])
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def adapter_worker(scene_path: str, resolution: int, npz: str) -> None:
    """The adapter subprocess: one warm-up, the median of three timed runs; prints a JSON
    line."""
    scene = softocc.load_scene(scene_path)
    dt, r = timed(lambda: sample(scene, method="hq", resolution=resolution,
                                 backend="moderngl"), 3)
    np.savez(npz, counts=r.counts, unoccluded=r.unoccluded)
    from softocc.adapters.moderngl import ModernGLContext

    with ModernGLContext(4, 4) as ctx:
        renderer = ctx.renderer
    print(json.dumps({"seconds": dt, "vertices": int(r.sampled.sum()), "npz": npz,
                      "renderer": renderer}))


def bench_scene(scene_path: str, configs: list, ref_samples: int, repeat: int,
                rays: tuple, max_vertices: int | None = None) -> tuple[list[dict], dict]:
    """Rows (method, us_per_vertex, visibility_error, irradiance_error) of one scene, and
    facts about it (vertices, reference cost and noise, the soft results by label)."""
    scene = softocc.load_scene(scene_path)
    base = sample(scene, method="hq", resolution=8)  # compiles, and fixes the vertex set
    sel = np.flatnonzero(base.sampled)
    n_vertices = len(sel)
    rows_eval = sel
    if max_vertices is not None and len(sel) > max_vertices:
        rows_eval = np.sort(np.random.default_rng(1).choice(sel, max_vertices, replace=False))
    pts, nrm = base.positions[rows_eval], base.normals[rows_eval]
    t = time.perf_counter()
    ref = reference(scene, pts, nrm, samples=ref_samples, passes=4, seed=7)
    info = {"vertices": n_vertices, "evaluated": len(rows_eval),
            "reference_seconds": time.perf_counter() - t, "reference": ref, "results": {}}
    err = Errors(ref, rows_eval)
    info["reference_noise"] = float(ref.irradiance_stderr[..., 0].sum(axis=1)[err.lit].mean()
                                    / err.e_ref[err.lit].mean())
    rows = []
    for label, kwargs in configs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the ratio-with-auto floor warning
            dt, r = timed(lambda kw=kwargs: sample(scene, **kw), repeat)
        info["results"][label] = r
        dv, de = err.of(r)
        rows.append({"scene": scene_path, "method": f"softocc {label}",
                     "us_per_vertex": dt / n_vertices * 1e6, "visibility_error": dv,
                     "irradiance_error": de})
    for n in rays:
        t = time.perf_counter()
        rr = reference(scene, pts, nrm, samples=n, passes=1, seed=11)
        dt = (time.perf_counter() - t) / len(rows_eval)
        dv, de = err(rr.visibility, rr.irradiance[..., 0].sum(axis=1))
        rows.append({"scene": scene_path, "method": f"embree rays N={n}",
                     "us_per_vertex": dt * 1e6, "visibility_error": dv,
                     "irradiance_error": de})
    return rows, info


# The chart's method families (key, legend label, colour) and estimator markers.
FAMILIES = (("hq", "softocc hq, fixed R", "C0"),
            ("auto", "softocc hq, resolution=\"auto\"", "C2"),
            ("lq5", "softocc lq5", "C4"), ("lq", "softocc lq", "C5"),
            ("embree", "Embree shadow rays", "C1"),
            ("adapter", "hq R=32 on llvmpipe (adapter, lean raw GL)", "C3"))
MARKERS = (("ratio", "o"), ("weighted", "s"), ("weighted_ratio", "^"), ("", "D"))


def _family(method: str) -> str:
    """The chart family of a bench row's method label."""
    if method.startswith("embree"):
        return "embree"
    if method.startswith(("adapter", "llvmpipe")):
        return "adapter"
    if " auto " in method:
        return "auto"
    return method.split()[1]  # "softocc hq|lq|lq5 ..."


def _estimator(method: str) -> str:
    """The estimator of a softocc row ('' for rays and the adapter)."""
    if not method.startswith("softocc"):
        return ""
    last = method.split()[-1]
    return last if last in ("ratio", "weighted", "weighted_ratio") else ""


def _short(method: str) -> str:
    """A Pareto point's label: its setting without the family and estimator."""
    m = method.replace("softocc ", "").replace("embree rays ", "")
    est = _estimator(method)
    if est:
        m = m[: -len(est)].strip()
    return m.replace("hq auto tol=", "auto ").replace("hq ", "")


def _label_pareto(ax, xs: np.ndarray, ys: np.ndarray, labels: list[str],  # noqa: ANN001 - an Axes
                  dx: float, gap: float = 0.04) -> None:
    """Label points of a log-log axis in a column just right of them, each label at least
    ``gap`` (axes fraction) above the next, with a thin leader line to its point."""
    x0, x1 = np.log(ax.get_xlim())
    y0, y1 = np.log(ax.get_ylim())
    fx = (np.log(xs) - x0) / (x1 - x0)
    fy = (np.log(ys) - y0) / (y1 - y0)
    order = np.argsort(-fy)
    placed = np.empty(len(fy))
    last = np.inf
    for i in order:  # from the top down: keep each label ``gap`` below the one above
        placed[i] = min(fy[i], last - gap)
        last = placed[i]
    for i, lab in enumerate(labels):
        ax.annotate(lab, (xs[i], ys[i]), xytext=(fx[i] + dx, placed[i]),
                    textcoords="axes fraction", fontsize=7, va="center",
                    arrowprops={"arrowstyle": "-", "color": "0.6", "lw": 0.5,
                                "shrinkA": 0, "shrinkB": 2})


def chart(rows: list[dict], path: Path, title: str, notes: list[str] = ()) -> None:
    """Time per vertex against error, log-log, for visibility and irradiance: colour by
    method family, marker by estimator, Pareto fronts of softocc and of the rays drawn and
    only their points labelled, the irradiance targets (1e-3, 3e-4) as horizontal lines;
    ``notes`` (the targets, met or missed) printed under the plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.lines
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(13, 7))
    times = np.array([r["us_per_vertex"] for r in rows])
    fam = np.array([_family(r["method"]) for r in rows])
    est = np.array([_estimator(r["method"]) for r in rows])
    colour = {k: c for k, _, c in FAMILIES}
    marker = dict(MARKERS)
    for ax, key, sub in ((axes[0], "visibility_error", "area-uniform visibility"),
                         (axes[1], "irradiance_error", "irradiance (relative)")):
        err = np.array([r[key] for r in rows])
        # hq at fixed R: one thin line per estimator through R = 8 ... 128.
        for e in ("ratio", "weighted", "weighted_ratio"):
            idx = np.flatnonzero((fam == "hq") & (est == e))
            idx = idx[np.argsort(times[idx])]
            ax.plot(times[idx], err[idx], "-", color=colour["hq"], lw=0.6, alpha=0.5)
        for i in range(len(rows)):
            ax.scatter(times[i], err[i], s=34, marker=marker[est[i]], color=colour[fam[i]],
                       edgecolors="white", linewidths=0.5, zorder=3)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(times.min() / 1.6, times.max() * 1.6)
        ax.set_ylim(err.min() / 1.8, err.max() * 1.8)
        for kinds, style, dx in (({"hq", "auto", "lq", "lq5"}, "k--", 0.07),
                                 ({"embree"}, "--", 0.03)):
            idx = np.flatnonzero(np.isin(fam, list(kinds)))
            f = idx[pareto(times[idx], err[idx])]
            ax.plot(times[f], err[f], style, lw=0.9, zorder=2,
                    **({"color": colour["embree"]} if style == "--" else {}))
            if style == "--" or key == "irradiance_error":  # softocc's visibility front is
                _label_pareto(ax, times[f], err[f],      # one column at ~7 µs: unlabelled
                              [_short(rows[j]["method"]) for j in f], dx)
        if key == "irradiance_error":
            for target in (1e-3, 3e-4):
                ax.axhline(target, color="0.55", ls=":", lw=0.9, zorder=1)
                ax.annotate(f"target {target:g}", (0.99, target), xycoords=("axes fraction",
                            "data"), ha="right", va="bottom", fontsize=7, color="0.4")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("time per vertex (µs, this machine, both cores)")
        ax.set_ylabel("mean error")
        ax.set_title(sub)
        ax.grid(True, which="major", color="0.92", lw=0.6)
    present = set(fam)
    fam_handles = [matplotlib.lines.Line2D([], [], ls="", marker="o", color=c, label=lab)
                   for k, lab, c in FAMILIES if k in present]
    fam_handles += [matplotlib.lines.Line2D([], [], ls="--", color="k", lw=0.9,
                                            label="softocc Pareto front"),
                    matplotlib.lines.Line2D([], [], ls="--", color=colour["embree"], lw=0.9,
                                            label="rays Pareto front")]
    est_handles = [matplotlib.lines.Line2D([], [], ls="", marker=m, color="0.3",
                                           label=e or "(no estimator: rays, llvmpipe)")
                   for e, m in MARKERS if e in set(est)]
    foot = 0.03 * len(notes)
    fig.legend(handles=fam_handles, fontsize=8, loc="lower left", ncol=4, title="method",
               title_fontsize=8, bbox_to_anchor=(0.03, foot + 0.005), frameon=False)
    fig.legend(handles=est_handles, fontsize=8, loc="lower right", ncol=2, title="estimator",
               title_fontsize=8, bbox_to_anchor=(0.99, foot + 0.005), frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, foot + 0.11, 1, 1))
    for i, note in enumerate(notes):
        fig.text(0.01, 0.03 * (len(notes) - i) - 0.02, note, fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def split_table(results: dict, vertices: int) -> list[str]:
    """Markdown lines: where each softocc row's time went, µs per sampled vertex (the
    last timed run's ``stats``): stages 1-4, stage 5's setup (light tests, analytic
    irradiance, occluder clusters), job building (frusta, culls, horizon quads, batch
    recording), the queries (the batches' runs) and the results."""
    lines = ["| softocc | stages 1-4 | setup | job building | queries | results |",
             "|---|---:|---:|---:|---:|---:|"]
    for label, r in results.items():
        s = r.stats["5-7 per vertex"]
        parts = [sum(v["seconds"] for k, v in r.stats.items() if not k.startswith("5")),
                 s["setup seconds"], s["seconds"] - s["setup seconds"] - s["query seconds"]
                 - s["result seconds"], s["query seconds"], s["result seconds"]]
        lines.append(f"| {label} | " + " | ".join(f"{x / vertices * 1e6:.2f}" for x in parts)
                     + " |")
    return lines


def table(rows: list[dict]) -> list[str]:
    """Markdown table lines of ``rows``."""
    lines = ["| method | µs per vertex | visibility error | irradiance error |",
             "|---|---:|---:|---:|"]
    lines += [f"| {r['method']} | {r['us_per_vertex']:.1f} | {r['visibility_error']:.2e} | "
              f"{r['irradiance_error']:.2e} |" for r in rows]
    return lines


def auto_kappa(truth: np.ndarray, unshadowed: np.ndarray, known: np.ndarray,
               pilot: tuple, fixed: dict, lit: np.ndarray, estimator: str) -> dict:
    """The per-class error of ``estimator`` at each of AUTO_LEVELS: mean |E_R - E_truth|
    per unit of unshadowed irradiance over the drawn (vertex, light) pairs of the class
    (``softocc.auto.auto_penumbra`` of the AUTO_PILOT run's ``pilot`` = (occluded,
    unoccluded weighted sums or counts, unoccluded counts); "clean" the other drawn pairs)
    at vertices ``lit`` (V,) by the reference.  ``truth``, ``unshadowed``, ``known`` (an
    auto run's pairs decided without drawing) and the pilot's: (V, L) arrays of the
    evaluated rows; ``fixed``: {R: irradiance (V, L)}.  Returns {"penumbra": (levels,),
    "clean": (levels,), "share": {class: its unshadowed irradiance / the truth's
    total}}."""
    drawn = ~known & (unshadowed > 0) & lit[:, None]
    pen = drawn & auto_penumbra(unshadowed, *pilot, estimator)
    out = {"share": {}}
    for name, m in (("penumbra", pen), ("clean", drawn & ~pen)):
        e = unshadowed[m].sum()
        out[name] = np.array([np.abs(fixed[R] - truth)[m].sum() / e if e > 0 else 0.0
                              for R in AUTO_LEVELS])
        out["share"][name] = float(e / max(truth[lit].sum(), 1e-300))
    return out


def auto_envelope(kappas: list[dict]) -> dict:
    """The largest per-class error over the scenes' ``auto_kappa`` tables, made
    non-increasing in R (a level is credited with no less error than any higher one)."""
    out = {}
    for name in ("penumbra", "clean"):
        env = np.max([k[name] for k in kappas], axis=0)
        out[name] = np.maximum.accumulate(env[::-1])[::-1]
    return out


def ceil2(v: float) -> str:
    """``v`` rounded up to two significant digits, as Python source (the model's tables
    may only err high)."""
    if v <= 0:
        return "0.0"
    e = int(np.floor(np.log10(v))) - 1
    m = int(np.ceil(round(v / 10.0 ** e, 9)))  # 10 ... 100
    if m == 100:
        m, e = 10, e + 1
    return f"{m / 10:g}e{e + 1}"


def auto_scene(path: str, repeat: int, ref_samples: int, fit: bool) -> dict:
    """--auto on one scene: the reference (at most 3,000 vertices), every estimator at the
    fixed R of AUTO_FIXED (up to 64 above FIT_MAX_VERTICES) and auto at TOLERANCES, timed
    in ``repeat`` interleaved rounds after a warm-up (the fastest: a shared host's load
    only ever adds), and when ``fit`` the
    per-class error tables against the converged run.  Returns {"vertices", "rows" (dict
    per config: label, estimator, kind, R or tolerance, us_per_vertex, irradiance_error),
    "kappa" {estimator: auto_kappa} or None}."""
    scene = softocc.load_scene(path)
    base = sample(scene, resolution=4)
    sel = np.flatnonzero(base.sampled)
    rows_eval = sel if len(sel) <= 3000 else np.sort(
        np.random.default_rng(1).choice(sel, 3000, replace=False))
    ref = reference(scene, base.positions[rows_eval], base.normals[rows_eval],
                    samples=ref_samples, passes=4, seed=7)
    err = Errors(ref, rows_eval)
    big = len(sel) > FIT_MAX_VERTICES
    fixed_rs = [R for R in AUTO_FIXED if not big or R <= 64]
    configs = [(f"hq R={R} {est}", est, "fixed", R, {"resolution": R, "estimator": est})
               for est in ESTIMATORS for R in fixed_rs]
    configs += [(f"hq auto tol={tol:g} {est}", est, "auto", tol,
                 {"resolution": "auto", "tolerance": tol, "estimator": est})
                for est in ESTIMATORS for tol in TOLERANCES]
    times: dict[str, list[float]] = {c[0]: [] for c in configs}
    results = {}
    # Timed on one thread: on a shared host each parallel region can wait a scheduler
    # quantum (~8 ms a kernel call measured on the 2-core development machine under
    # load), which would rank the settings by their number of kernel calls, not their work.
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    for round_ in range(repeat + 1):
        for label, _, _, _, kw in configs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # tolerances the model cannot reach
                t = time.perf_counter()
                results[label] = sample(scene, **kw)
                dt = time.perf_counter() - t
            if round_:
                times[label].append(dt)
    numba.set_num_threads(threads)
    rows = []
    for label, est, kind, x, _ in configs:
        rows.append({"scene": path, "method": label, "estimator": est, "kind": kind,
                     "setting": x, "us_per_vertex": min(times[label])
                     / len(sel) * 1e6, "irradiance_error": err.of(results[label])[1]})
    kappa = None
    if fit and not big:
        truth = sample(scene, resolution=TRUTH_R, estimator="weighted_ratio")
        lit = err.lit
        kappa = {}
        for est in ESTIMATORS:
            known = results[f"hq auto tol={TOLERANCES[0]:g} {est}"].known[rows_eval]
            p = results[f"hq R={AUTO_PILOT} {est}"]
            a, b = ((p.counts, p.unoccluded) if est == "ratio"
                    else (p.weighted, p.weighted_unoccluded))
            pilot = (a[rows_eval], b[rows_eval], p.unoccluded[rows_eval])
            fixed = {R: results[f"hq R={R} {est}"].irradiance[rows_eval][..., 0]
                     for R in AUTO_LEVELS}
            kappa[est] = auto_kappa(truth.irradiance[rows_eval][..., 0],
                                    truth.unshadowed[rows_eval][..., 0], known, pilot, fixed,
                                    lit, est)
    return {"vertices": len(sel), "rows": rows, "kappa": kappa}


def auto_summary(rows: list[dict]) -> list[dict]:
    """Per scene, estimator and tolerance: auto's measured error and time; the smallest
    (cheapest) fixed R whose measured error meets the tolerance, its time and auto's time
    over it; and auto's time over that of the fixed-R front at auto's own error
    (``time_at``, log-log between the fixed R; None when no fixed R reaches it)."""
    out = []
    for r in rows:
        if r["kind"] != "auto":
            continue
        fixed = sorted((f for f in rows if f["kind"] == "fixed" and f["scene"] == r["scene"]
                        and f["estimator"] == r["estimator"]), key=lambda f: f["setting"])
        meet = [f for f in fixed if f["irradiance_error"] <= r["setting"]]
        best = meet[0] if meet else None
        same = time_at(np.array([f["us_per_vertex"] for f in fixed]),
                       np.array([f["irradiance_error"] for f in fixed]),
                       r["irradiance_error"])
        out.append({"scene": r["scene"], "estimator": r["estimator"],
                    "tolerance": r["setting"], "error": r["irradiance_error"],
                    "us_per_vertex": r["us_per_vertex"],
                    "fixed_R": best["setting"] if best else None,
                    "fixed_us": best["us_per_vertex"] if best else None,
                    "time_ratio": r["us_per_vertex"] / best["us_per_vertex"] if best
                    else None,
                    "same_error_ratio": r["us_per_vertex"] / same if np.isfinite(same)
                    else None})
    return out


def auto_chart(rows: list[dict], path: Path) -> None:
    """Per scene, error against time: fixed R joined per estimator, auto starred at each
    tolerance (its value drawn as a short dash at the star's time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    cols = 3
    fig, axes = plt.subplots((len(scenes) + cols - 1) // cols, cols,
                             figsize=(5 * cols, 4 * ((len(scenes) + cols - 1) // cols)),
                             squeeze=False)
    for ax, scene in zip(axes.ravel(), scenes, strict=False):
        for c, est in zip(("C0", "C1", "C2"), ESTIMATORS, strict=True):
            mine = [r for r in rows if r["scene"] == scene and r["estimator"] == est]
            fx = [r for r in mine if r["kind"] == "fixed"]
            au = [r for r in mine if r["kind"] == "auto"]
            ax.plot([r["us_per_vertex"] for r in fx], [r["irradiance_error"] for r in fx],
                    "o-", c=c, ms=3, lw=0.8, label=f"fixed R, {est}")
            for r in fx:
                ax.annotate(str(r["setting"]), (r["us_per_vertex"], r["irradiance_error"]),
                            fontsize=5, xytext=(2, 2), textcoords="offset points")
            ax.scatter([r["us_per_vertex"] for r in au], [r["irradiance_error"] for r in au],
                       marker="*", s=80, c=c, zorder=3, label=f"auto, {est}")
            ax.scatter([r["us_per_vertex"] for r in au], [r["setting"] for r in au],
                       marker="_", s=120, c=c, zorder=3)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(Path(scene).name, fontsize=9)
        ax.set_xlabel("µs per vertex", fontsize=8)
        ax.set_ylabel("irradiance error", fontsize=8)
    for ax in axes.ravel()[len(scenes):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=6)
    fig.suptitle("resolution=\"auto\" (stars; its tolerance: the dash above or below) "
                 "against fixed R (dots, labelled R)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def auto_main(args: argparse.Namespace, out: Path) -> None:
    """--auto: calibrate and chart resolution="auto" (see the module docstring)."""
    paths = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "scenes").glob("*.toml"))]
    if args.quick:
        paths = [args.scene]
    studies = {p: auto_scene(p, args.repeat or 3, 1024 if args.quick else 4096, True)
               for p in paths}
    studies.update({p: auto_scene(p, args.repeat or 3, 1024 if args.quick else 4096, False)
                    for p in args.holdout})
    rows = [r for s in studies.values() for r in s["rows"]]
    fitted = {p: s["kappa"] for p, s in studies.items() if s["kappa"] is not None}
    model = {est: auto_envelope([k[est] for k in fitted.values()]) for est in ESTIMATORS}
    lines = ["# resolution=\"auto\": its error model and its calibration", "",
             f"Per estimator and job class, the mean irradiance error per unit of unshadowed "
             f"irradiance at R = {', '.join(map(str, AUTO_LEVELS))}, against `weighted_ratio` "
             f"at R = {TRUTH_R} (classes from the R = {AUTO_PILOT} pilot; share: the class's "
             "unshadowed irradiance / the scene's shadowed total).", "",
             "| scene | estimator | class | share | " + " | ".join(f"R={R}" for R in AUTO_LEVELS)
             + " |", "|---|---|---|---:|" + "---:|" * len(AUTO_LEVELS)]
    for p, k in fitted.items():
        for est in ESTIMATORS:
            for c in ("penumbra", "clean"):
                lines.append(f"| `{p}` | {est} | {c} | {k[est]['share'][c]:.3f} | "
                             + " | ".join(f"{v:.2e}" for v in k[est][c]) + " |")
    lines += ["", "Their envelope (`softocc.auto.AUTO_MODEL`):", "", "```python",
              "AUTO_MODEL = {"]
    for est in ESTIMATORS:
        lines.append(f'    "{est}": {{' + ", ".join(
            f'"{c}": (' + ", ".join(ceil2(v) for v in model[est][c]) + ")"
            for c in ("penumbra", "clean")) + "},")
    lines += ["}", "```", "", "Calibration: auto's measured error (against the reference, "
              "as `tools/bench.py` measures it) at each tolerance, and the cheapest fixed R "
              "whose measured error meets the tolerance, auto's time over its time, and "
              "over the time the fixed-R front needs for auto's own error (interpolated "
              "log-log). Times: µs per vertex on one thread (see `auto_scene`), the fastest "
              f"of {args.repeat or 3} interleaved rounds. The scenes after `{paths[-1]}` "
              "are held out of the fit; **over**: the measured error exceeds the tolerance "
              "(`sample()` warned for each such row: the model cannot reach it).", "",
              "| scene | estimator | tolerance | auto error | auto µs | cheapest fixed R | "
              "its µs | time ratio | at auto's error |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for s in auto_summary(rows):
        fixed = ("none | - | -" if s["fixed_R"] is None else
                 f"{s['fixed_R']} | {s['fixed_us']:.1f} | {s['time_ratio']:.2f}")
        same = "-" if s["same_error_ratio"] is None else f"{s['same_error_ratio']:.2f}"
        verdict = "" if s["error"] <= s["tolerance"] else " **over**"
        lines.append(f"| `{s['scene']}` | {s['estimator']} | {s['tolerance']:g} | "
                     f"{s['error']:.2e}{verdict} | {s['us_per_vertex']:.1f} | {fixed} | "
                     f"{same} |")
    with open(out / "auto.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "auto.md").write_text("\n".join(lines) + "\n")
    auto_chart(rows, out / "auto.png")
    print("\n".join(lines))
    if args.docs:
        (ROOT / "docs").mkdir(exist_ok=True)
        shutil.copy(out / "auto.md", ROOT / "docs" / "auto.md")
        shutil.copy(out / "auto.png", ROOT / "docs" / "auto.png")
    print(f"wrote {out / 'auto.csv'}, {out / 'auto.md'}, {out / 'auto.png'}")


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and write its CSV, markdown tables and chart."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--adapter-worker"]:
        adapter_worker(argv[1], int(argv[2]), argv[3])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/boxes.toml")
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run)")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per row (median)")
    ap.add_argument("--others", action="store_true", help="also every other scene in scenes/")
    ap.add_argument("--no-adapter", action="store_true", help="skip the llvmpipe rows")
    ap.add_argument("--docs", action="store_true", help="copy bench.md/png to docs/")
    ap.add_argument("--auto", action="store_true",
                    help="calibrate resolution='auto' on every scene instead (auto.md/png)")
    ap.add_argument("--holdout", nargs="*", default=[],
                    help="with --auto: scene files measured but not fitted")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.auto:
        auto_main(args, out)
        return
    repeat = args.repeat or (1 if args.quick else 3)

    rows, info = bench_scene(args.scene, softocc_configs(args.quick),
                             1024 if args.quick else 4096, repeat,
                             RAYS[:3] if args.quick else RAYS)
    notes = []
    if not args.no_adapter:
        soft32 = info["results"].get("hq R=32 ratio")
        soft_t = next(r["us_per_vertex"] for r in rows if r["method"] == "softocc hq R=32 ratio")
        for lp, name in ((None, "default threads"), ("0", "LP_NUM_THREADS=0")):
            a = adapter_run(args.scene, 32, lp, out)
            if "error" in a:
                notes.append(f"- adapter ({name}): not run: {a['error']}")
                continue
            counts = np.load(a["npz"])
            same = bool(np.array_equal(counts["counts"], soft32.counts)
                        and np.array_equal(counts["unoccluded"], soft32.unoccluded))
            us = a["seconds"] / a["vertices"] * 1e6
            dv, de = Errors(info["reference"], np.flatnonzero(soft32.sampled)).of(soft32)
            rows.append({"scene": args.scene, "method": f"adapter llvmpipe {name} hq R=32",
                         "us_per_vertex": us, "visibility_error": dv, "irradiance_error": de})
            notes.append(f"- softocc `hq` R=32 vs the adapter on {a['renderer']} ({name}): "
                         f"{us / soft_t:.1f}x faster; counts identical: "
                         f"{'yes' if same else 'NO'}")
            for deferred in (False, True):
                lean = lean_run(args.scene, 32, lp, deferred)
                if "error" in lean:
                    notes.append(f"- lean loop ({name}): not run: {lean['error']}")
                    continue
                lus = lean["seconds"] / lean["vertices"] * 1e6
                how = "counts read at the end" if deferred else "counts read per vertex"
                rows.append({"scene": args.scene, "method": f"llvmpipe lean loop {name} "
                             f"({how}) hq R=32", "us_per_vertex": lus,
                             "visibility_error": dv, "irradiance_error": de})
                ok = "yes" if lean["same"] else "NO"
                if deferred:
                    notes.append(f"- the adapter vs the lean loop reading at the end ({name})"
                                 f": {us / lus:.2f}x its time (target at LP_NUM_THREADS=0: "
                                 f"<= 1.5x); counts identical: {ok}")
                    continue
                want = 40 if lp is None else 5
                notes.append(f"- softocc `hq` R=32 vs the lean raw-GL loop on llvmpipe "
                             f"({name}, {lus:.1f} µs per vertex): {lus / soft_t:.1f}x faster "
                             f"(target >= {want}x: {'met' if lus / soft_t >= want else 'MISSED'}"
                             f"); counts identical: {ok}")

    soft = [r for r in rows if r["method"].startswith("softocc")]
    rays = [r for r in rows if r["method"].startswith("embree")]
    st = np.array([r["us_per_vertex"] for r in soft])
    se = np.array([r["irradiance_error"] for r in soft])
    rt = np.array([r["us_per_vertex"] for r in rays])
    re_ = np.array([r["irradiance_error"] for r in rays])
    for target in (1e-3, 3e-4):
        a, b = time_at(st, se, target), time_at(rt, re_, target)
        if not np.isfinite(a):
            notes.append(f"- irradiance error {target:g}: no softocc setting here reaches it "
                         "(target >= 3x faster than rays: MISSED)")
        elif not np.isfinite(b):
            notes.append(f"- irradiance error {target:g}: softocc's best needs {a:.1f} µs per "
                         f"vertex; no ray count here reaches it (target >= 3x: met, as a "
                         "lower bound)")
        else:
            verdict = "met" if b >= 3 * a else "MISSED"
            notes.append(f"- irradiance error {target:g}: softocc's best needs {a:.1f} µs per "
                         f"vertex, Embree rays {b:.1f} µs: {b / a:.1f}x (target >= 3x: "
                         f"{verdict})")
    # A power law through the fixed-R errors (resolution="auto" models errors per class:
    # --auto).
    fits = []
    for est in ESTIMATORS:
        pts = [(int(r["method"].split("R=")[1].split()[0]), r["irradiance_error"])
               for r in soft if r["method"].startswith("softocc hq R=")
               and r["method"].endswith(f" {est}")]
        if len(pts) >= 2:
            x, y = np.array(pts, dtype=float).T
            use = x <= 32 if est == "ratio" else x > 0  # ratio flattens above R = 32
            k, p = fit_power(x[use], y[use])
            fits.append(f"`{est}`: k = {k:.3g}, p = {p:.2f}")
    notes.append("- fitted irradiance error k R^-p of `hq` over the scene (for comparison; "
                 "`resolution=\"auto\"` models it per job class: `tools/bench.py --auto`, "
                 "docs/auto.md): " + "; ".join(fits))

    with open(out / "bench.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"Scene `{args.scene}`: {info['vertices']} vertices; reference: Embree, "
             f"{info['reference'].samples} stratified samples x {info['reference'].passes} "
             f"passes on both cores ({info['reference_seconds']:.1f} s), its own irradiance "
             f"noise {info['reference_noise']:.1e} (relative).", "", *table(rows), "", *notes,
             "", *split_table(info["results"], info["vertices"])]

    if args.others:
        lines += ["", "Other scenes (softocc at R = 32 and auto, Embree N = 256; errors on at "
                  "most 3,000 vertices, reference 1,024 samples x 4 passes):", "",
                  "| scene | vertices | method | µs per vertex | irradiance error |",
                  "|---|---:|---|---:|---:|"]
        configs = [("hq R=32 ratio", {"resolution": 32}),
                   ("hq R=32 weighted_ratio", {"resolution": 32, "estimator": "weighted_ratio"}),
                   ("hq auto tol=0.001 weighted_ratio",
                    {"resolution": "auto", "tolerance": 1e-3, "estimator": "weighted_ratio"}),
                   ("lq5 R=32 ratio", {"method": "lq5", "resolution": 32})]
        for path in sorted((ROOT / "scenes").glob("*.toml")):
            rel = str(path.relative_to(ROOT))
            if Path(rel) == Path(args.scene):
                continue
            orows, oinfo = bench_scene(str(path), configs, 1024, 1, (256,), 3000)
            rows += orows
            lines += [f"| `{rel}` | {oinfo['vertices']} | {r['method']} | "
                      f"{r['us_per_vertex']:.1f} | {r['irradiance_error']:.2e} |"
                      for r in orows]
        with open(out / "bench.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    (out / "bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    chart([r for r in rows if r["scene"] == args.scene], out / "bench.png",
          f"{args.scene}: time against error, softocc, Embree shadow rays, llvmpipe",
          [n.lstrip("- ").replace("`", "").replace("MISSED", "missed")
           for n in notes if "target" in n])
    if args.docs:
        docs = ROOT / "docs"
        docs.mkdir(exist_ok=True)
        shutil.copy(out / "bench.md", docs / "bench.md")
        shutil.copy(out / "bench.png", docs / "bench.png")
    print(f"wrote {out / 'bench.csv'}, {out / 'bench.md'}, {out / 'bench.png'}")


if __name__ == "__main__":
    main()
