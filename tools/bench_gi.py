"""Global illumination figures: time and error of ``softocc.global_illumination``.

Prints, on this machine: the direct pass, form factors and bounces of the Cornell box and
of ``scenes/room.toml`` at hemicube R = 8 ... 64 and 1, 3, 8 bounces, with the defaults
(hidden elements, sub-patches) and on the scenes' own triangles as patches, and their
total-irradiance error against the stored Mitsuba references
(``docs/gi_reference_{cornell,room}.npz`` at 3 bounces, ``..._b1`` / ``..._b8`` at 1 and
8, made by ``tools/gi_reference.py``); Jacobi against progressive refinement (Southwell
shooting) per second of solving; ``--chart`` the chart docs/gi.png; with ``--refine
CACHE`` also the image error of refined against uniformly subdivided meshes (in the
chart); ``scenes/large.toml`` with 3 bounces (``--large``).

    python tools/bench_gi.py [--chart] [--refine /tmp/gi_dense.npy] [--large]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import softocc  # noqa: E402
from softocc.radiosity import global_illumination  # noqa: E402
from softocc.sampling import sample  # noqa: E402


def irradiance_image(gi) -> np.ndarray:
    """(H, W, 3) the camera's view of ``gi.total`` interpolated across each triangle from
    its vertices (what the shaded image shows before albedo and tone mapping); NaN where
    no object is."""
    from softocc.shade import id_buffer, object_pixels, pixel_rays

    scn = gi.scene
    ids = id_buffer(scn)
    eye, dirs = pixel_rays(scn.camera)
    out = np.full(ids.shape + (3,), np.nan)
    rows = gi.result.object_vertices
    for k, _, mask, corners, bary in object_pixels(scn, ids, eye, dirs):
        out[mask] = np.einsum("pk,pkc->pc", bary, gi.total[rows[k][corners]])
    return out


def image_error(image: np.ndarray, reference: np.ndarray) -> float:
    """nMAE of ``image`` against ``reference`` over the pixels where both show an object
    (a silhouette pixel may fall to another triangle on a refined mesh)."""
    both = ~(np.isnan(image).any(axis=-1) | np.isnan(reference).any(axis=-1))
    return float(np.abs(image[both] - reference[both]).mean() / np.abs(reference[both]).mean())


REFINE_R = 16  # R does not limit the error (2.4e-2 at R = 16 ... 64): the cheapest
REFERENCE_EDGE = 0.05


def refinement(scn, cache: Path | None) -> list[tuple[str, int, float, float]]:
    """(mesh, object vertices, seconds, image error) for uniform subdivision and for
    refinement where the light changes, 3 bounces at hemicube R = ``REFINE_R``, against
    the image of a uniformly dense mesh (``max_edge`` = ``REFERENCE_EDGE``; stored in
    ``cache`` when given, it takes minutes)."""
    if cache is not None and cache.exists():
        ref = np.load(cache)
    else:
        ref = irradiance_image(global_illumination(scn, REFINE_R, 3, max_edge=REFERENCE_EDGE))
        if cache is not None:
            np.save(cache, ref)
    out = []
    runs = [(f"uniform max_edge {e}", {"max_edge": e}) for e in (None, 0.3, 0.15, 0.1)]
    runs += [(f"refine {tol}, 3 levels", {"refine": (tol, 3)}) for tol in (0.6, 0.4, 0.25)]
    runs += [(f"max_edge 0.3 + refine {tol}, 2 levels", {"max_edge": 0.3, "refine": (tol, 2)})
             for tol in (0.4, 0.25, 0.15)]
    for name, kw in runs:
        t = time.perf_counter()
        gi = global_illumination(scn, REFINE_R, 3, **kw)
        dt = time.perf_counter() - t
        out.append((name, len(gi.result.positions), dt,
                    image_error(irradiance_image(gi), ref)))
    return out


def chart(rows: dict, refined: list | None, path: Path) -> None:
    """docs/gi.png: nMAE against the path tracer vs seconds beyond the direct pass, per
    scene (``rows[scene]``: (R, bounces, seconds, nMAE)), and the refinement's image
    error vs vertices (``refined``: ``refinement``'s rows) when given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2 if refined else 1, figsize=(11 if refined else 6, 4.2),
                             squeeze=False)
    ax = axes[0, 0]
    for (name, pts), color in zip(rows.items(), ("tab:blue", "tab:orange"), strict=False):
        R, _, sec, err = (np.array(c) for c in zip(*pts, strict=True))
        B = np.array([p[1] for p in pts])
        for b, marker in ((1, "v"), (3, "o"), (8, "^")):
            m = B == b
            if m.any():
                ax.plot(sec[m], err[m], marker, ls=":", lw=0.8, color=color,
                        alpha=0.5 + b / 16, label=f"{name}, {b} bounce{'s' if b > 1 else ''}")
        for r, x, y in zip(R[B == 3], sec[B == 3], err[B == 3], strict=True):
            ax.annotate(f"R={r}", (x, y), textcoords="offset points", xytext=(4, 4),
                        fontsize=8)
    ax.axhline(1e-2, color="k", ls="--", lw=1, label="target 1e-2")
    ax.set(xscale="log", yscale="log", xlabel="seconds beyond the direct pass (2 cores)",
           ylabel="nMAE of total irradiance per vertex\nvs Mitsuba path tracer",
           title="GI error vs time, hemicube R = 8 ... 64 (busy host)")
    ax.legend(fontsize=8)
    if refined:
        ax = axes[0, 1]
        for key, style, label in (("uniform", "s-", "uniform (max_edge)"),
                                  ("refine", "o-", "refine where light changes"),
                                  ("max_edge 0.3 +", "^-", "max_edge 0.3 + refine")):
            pts = [(n, e) for name, n, _, e in refined if name.startswith(key)]
            if pts:
                n, e = zip(*sorted(pts), strict=True)
                ax.plot(n, e, style, label=label)
        ax.set(xscale="log", yscale="log", xlabel="object vertices",
               ylabel="image nMAE vs uniformly dense mesh",
               title="Cornell box: refined vs uniform (R = 16, 3 bounces)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def reference_path(stem: str, bounces: int) -> Path:
    """The stored Mitsuba reference of scene ``stem`` at ``bounces`` (3: no suffix)."""
    tail = "" if bounces == 3 else f"_b{bounces}"
    return ROOT / "docs" / f"gi_reference_{stem}{tail}.npz"


def reference_error(gi, path: Path) -> float | None:
    """nMAE of ``gi.total`` against the stored reference (rows matched by position and
    normal), or None when it is missing or was made with other bounces."""
    if not path.exists():
        return None
    ref = np.load(path)
    if int(ref["bounces"]) != gi.bounces:
        return None
    key = {tuple(np.round(np.r_[p, n], 9)): i
           for i, (p, n) in enumerate(zip(gi.positions, gi.normals, strict=True))}
    # the original vertices are vertices of a refined mesh too
    rows = np.array([key[tuple(np.round(np.r_[p, n], 9))]
                     for p, n in zip(ref["positions"], ref["normals"], strict=True)])
    total = ref["direct"] + ref["indirect"]
    return float(np.abs(gi.total[rows] - total).mean() / np.abs(total).mean())


@nb.njit(cache=True)
def southwell(col_ptr: np.ndarray, col_rows: np.ndarray, col_f: np.ndarray,
              vert_ptr: np.ndarray, vert_tris: np.ndarray, corners: np.ndarray,
              gain: np.ndarray, area: np.ndarray, direct: np.ndarray,
              shots: int) -> np.ndarray:
    """Progressive refinement of E = E_d + F B(E): shoot the patch of most unshot power
    (area x unshot pi B) to every vertex that sees it, ``shots`` times."""
    E = direct.copy()
    T = corners.shape[0]
    U = np.zeros((T, 3))
    for t in range(T):
        for c in range(3):
            U[t, c] = gain[t, c] * (direct[corners[t, 0], c] + direct[corners[t, 1], c]
                                    + direct[corners[t, 2], c])
    for _ in range(shots):
        best, t = -1.0, 0
        for s in range(T):
            p = area[s] * (U[s, 0] + U[s, 1] + U[s, 2])
            if p > best:
                best, t = p, s
        u0, u1, u2 = U[t, 0], U[t, 1], U[t, 2]
        U[t, 0] = U[t, 1] = U[t, 2] = 0.0
        for k in range(col_ptr[t], col_ptr[t + 1]):
            v = col_rows[k]
            f = col_f[k]
            E[v, 0] += f * u0
            E[v, 1] += f * u1
            E[v, 2] += f * u2
            for m in range(vert_ptr[v], vert_ptr[v + 1]):
                s = vert_tris[m]
                U[s, 0] += gain[s, 0] * f * u0
                U[s, 1] += gain[s, 1] * f * u1
                U[s, 2] += gain[s, 2] * f * u2
    return E


def solvers(gi) -> list[tuple[str, float, float]]:
    """(solver, seconds, relative error against the converged solution) for Jacobi
    sweeps and progressive refinement shots on ``gi``'s form factors."""
    F = gi.form_factors.tocsr()
    p = gi.patches
    gain = p.albedo / 3.0
    E_d = gi.direct
    E = E_d
    for _ in range(200):
        E = E_d + F @ (gain * E[p.corners].sum(axis=1))
    exact = E
    out = []
    for n in (1, 2, 3, 5, 8, 12):
        t = time.perf_counter()
        E = E_d
        for _ in range(n):
            E = E_d + F @ (gain * E[p.corners].sum(axis=1))
        dt = time.perf_counter() - t
        out.append((f"Jacobi {n} sweeps", dt, float(np.abs(E - exact).sum()
                                                     / np.abs(exact).sum())))
    C = F.tocsc()
    area = np.linalg.norm(np.cross(p.positions[:, 1] - p.positions[:, 0],
                                   p.positions[:, 2] - p.positions[:, 0]), axis=1) / 2
    order = np.argsort(p.corners.reshape(-1), kind="stable")
    vert_tris = (order // 3).astype(np.int64)
    vert_ptr = np.searchsorted(p.corners.reshape(-1)[order], np.arange(len(E_d) + 1))
    args = (C.indptr.astype(np.int64), C.indices.astype(np.int64), C.data, vert_ptr,
            vert_tris, p.corners.astype(np.int64), gain, area, E_d)
    southwell(*args, 1)  # compile
    T = len(p.corners)
    for frac in (0.25, 0.5, 1, 2, 4):
        t = time.perf_counter()
        E = southwell(*args, int(frac * T))
        dt = time.perf_counter() - t
        out.append((f"progressive {frac:g} T shots", dt,
                    float(np.abs(E - exact).sum() / np.abs(exact).sum())))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--large", action="store_true", help="also scenes/large.toml, 3 bounces")
    ap.add_argument("--refine", type=Path, metavar="CACHE", default=None,
                    help="also the refinement study (its dense reference image cached in "
                         "CACHE, .npy: minutes to make) and docs/gi.png")
    ap.add_argument("--chart", action="store_true", help="write docs/gi.png (error vs "
                    "time) without the refinement study")
    args = ap.parse_args()
    scn = softocc.load_scene(ROOT / "scenes" / "cornell.toml")
    global_illumination(scn, 8, 1)  # compile / load the kernels
    rows, keep = {}, None
    for name, stem in (("Cornell box", "cornell"), ("room", "room")):
        s_scn = softocc.load_scene(ROOT / "scenes" / f"{stem}.toml")
        t = time.perf_counter()
        direct = sample(s_scn, mode="global", estimator="weighted_ratio")
        print(f"{name}: {len(direct.positions)} object vertices; direct pass (global, hq "
              f"R=32 weighted_ratio) {time.perf_counter() - t:.3f} s")
        print("| patches | R | bounces | form factors s | bounces s | total beyond direct s "
              "| nMAE |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        rows[name] = []
        runs = [("own", 32, 3)] + [("split", R, b) for R in (8, 16, 32, 64) for b in (1, 3, 8)]
        for kind, R, b in runs:
            # "own": the scene's triangles as patches (on the direct pass above);
            # "split": the defaults, hidden elements and sub-patches (their own direct pass)
            gi = (global_illumination(s_scn, R, b, result=direct) if kind == "own" else
                  global_illumination(s_scn, R, b))
            err = reference_error(gi, reference_path(stem, b))
            s = gi.stats
            sec = s["form factors"] + s["bounces"]
            print(f"| {kind} | {R} | {b} | {s['form factors']:.3f} | {s['bounces']:.4f} | "
                  f"{sec:.3f} | {'-' if err is None else f'{err:.2e}'} |", flush=True)
            if err is not None and kind == "split":
                rows[name].append((R, b, sec, err))
            if stem == "cornell" and kind == "own":
                keep = gi
    for edge in (0.3, 0.1):
        t = time.perf_counter()
        gi = global_illumination(scn, 32, 3, max_edge=edge)
        err = reference_error(gi, ROOT / "docs" / "gi_reference_cornell.npz")
        print(f"refined to max_edge {edge}: {len(gi.positions)} vertices, "
              f"{time.perf_counter() - t:.2f} s with its direct pass, nMAE "
              f"{'-' if err is None else f'{err:.2e}'} (at the original vertices)")
    print(f"form factors stored: {keep.form_factors.nnz} of {keep.form_factors.shape} "
          f"({keep.form_factors.nnz * 12 / 1e6:.1f} MB)")
    print("| solver | s | error vs converged |")
    print("|---|---:|---:|")
    for name, dt, err in solvers(keep):
        print(f"| {name} | {dt:.4f} | {err:.2e} |")
    if args.chart and not args.refine:
        chart(rows, None, ROOT / "docs" / "gi.png")
    if args.refine:
        print("| mesh | object vertices | s | image nMAE |")
        print("|---|---:|---:|---:|")
        refined = refinement(scn, args.refine)
        for name, n, dt, err in refined:
            print(f"| {name} | {n} | {dt:.2f} | {err:.2e} |")
        chart(rows, refined, ROOT / "docs" / "gi.png")
    if args.large:
        big = softocc.load_scene(ROOT / "scenes" / "large.toml")
        t = time.perf_counter()
        gi = global_illumination(big, 32, 3)
        print(f"large.toml: {len(gi.positions)} vertices, {len(gi.patches.corners)} patches, "
              f"{gi.stats.get('receivers', len(gi.positions))} gathering: "
              f"{time.perf_counter() - t:.1f} s ({gi.stats}), nnz {gi.form_factors.nnz}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
