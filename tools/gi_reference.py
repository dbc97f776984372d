"""An independent global-illumination reference: Mitsuba 3's path tracer at the vertices.

None of softocc's code computes it: Mitsuba's own BVH, light transport and sampling (the
llvm_ad_rgb variant; ``pip install mitsuba==3.8.0 drjit==1.3.1``, on the system's
libLLVM-15 via ``DRJIT_LIBLLVM_PATH``: 3.9 / drjit 1.5 crash on LLVM 15).  Same light model
as softocc: one-sided emitters of radiance intensity x color, one-sided Lambertian
surfaces of the material color (the lights' of ``light_albedo``), irradiance
E = integral of L V cos dw over the hemisphere (no 1 / pi).  At each vertex:

- direct: the area integral L V cos_r cos_l / r^2 dA over each light's triangles, points
  stratified per triangle, visibility from Mitsuba's ``ray_test``;
- indirect with k bounces: pi x the mean radiance along cosine-weighted rays from the
  vertex, Mitsuba's ``path`` integrator with max_depth = k + 1, less the radiance the
  first hit emits (the direct part above), so light reflected by an emitter counts.

Each estimate comes with its standard error over independent passes.  ``python
tools/gi_reference.py`` checks an unoccluded light against Lambert's formula, then prints
the Cornell box's reference figures.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

LLVM = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1"


def mitsuba():
    """Mitsuba with the llvm_ad_rgb variant set (its LLVM found as the module says)."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ and Path(LLVM).exists():
        os.environ["DRJIT_LIBLLVM_PATH"] = LLVM
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    return mi


def mitsuba_scene(scene, light_albedo: float = 0.8):
    """``scene`` as a Mitsuba scene: every object and light a mesh with flat normals (front
    by counter-clockwise winding), a one-sided diffuse BSDF, area emitters on the
    lights (radiance intensity x color)."""
    mi = mitsuba()
    d = {"type": "scene"}

    def mesh(name: str, pos: np.ndarray, tri: np.ndarray, rgb: np.ndarray, emit=None):
        props = mi.Properties()
        props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance":
                                      {"type": "rgb", "value": [float(c) for c in rgb]}})
        if emit is not None:
            props["emitter"] = mi.load_dict({"type": "area", "radiance":
                                             {"type": "rgb", "value": emit}})
        m = mi.Mesh(name, len(pos), len(tri), props)
        params = mi.traverse(m)
        params["vertex_positions"] = mi.Float(np.asarray(pos, np.float32).ravel())
        params["faces"] = mi.UInt32(np.asarray(tri, np.uint32).ravel())
        params.update()
        return m

    for k, o in enumerate(scene.objects):
        if o.material.texture is not None:
            raise ValueError(f"object {o.name!r}: textures are not modelled here")
        d[f"o{k}"] = mesh(o.name, o.positions, o.triangles, o.material.color)
    for k, lt in enumerate(scene.lights):
        if lt.kind != "area" or lt.two_sided:
            raise ValueError(f"light {lt.name!r}: only one-sided area lights are modelled")
        d[f"l{k}"] = mesh(lt.name, lt.positions, lt.triangles, np.full(3, light_albedo),
                          [float(c) * lt.intensity for c in lt.color])
    return mi.load_dict(d)


def _frame(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(normals, t)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def direct(mscene, scene, points: np.ndarray, normals: np.ndarray, n: int = 64,
           seed: int = 0) -> np.ndarray:
    """(V, 3) direct irradiance: per light triangle n x n stratified area samples, each a
    Mitsuba shadow ray."""
    mi = mitsuba()
    rng = np.random.default_rng(seed)
    E = np.zeros((len(points), 3))
    for lt in scene.lights:
        radiance = lt.intensity * np.asarray(lt.color, float)
        for tri in np.asarray(lt.positions)[np.asarray(lt.triangles)]:
            cross = np.cross(tri[1] - tri[0], tri[2] - tri[0])
            area = np.linalg.norm(cross) / 2
            nl = cross / (2 * area)
            g = (np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2)
                 + rng.random((n * n, 2))) / n
            flip = g.sum(axis=1) > 1
            g[flip] = 1 - g[flip]
            y = tri[0] + g[:, :1] * (tri[1] - tri[0]) + g[:, 1:] * (tri[2] - tri[0])
            d = y[None] - points[:, None]  # (V, S, 3)
            r2 = (d * d).sum(-1)
            r = np.sqrt(r2)
            cos_r = np.einsum("vsc,vc->vs", d, normals) / r
            cos_l = -np.einsum("vsc,c->vs", d, nl) / r
            ok = (cos_r > 0) & (cos_l > 0)
            o = np.repeat(points, n * n, axis=0)
            u = (d / r[..., None]).reshape(-1, 3)
            ray = mi.Ray3f(mi.Point3f(*(o.T.astype(np.float32))),
                           mi.Vector3f(*(u.T.astype(np.float32))))
            ray.maxt = mi.Float((r.ravel() * (1 - 1e-4)).astype(np.float32))
            hit = np.asarray(mscene.ray_test(ray)).reshape(r.shape)
            g_term = np.where(ok & ~hit, cos_r * cos_l / r2, 0.0)
            E += radiance * (g_term.mean(axis=1) * area)[:, None]
    return E


def indirect(mscene, points: np.ndarray, normals: np.ndarray, bounces: int,
             spp: int = 4096, passes: int = 4, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) indirect irradiance with ``bounces`` bounces and its standard error (V, 3)
    over ``passes`` independent passes of ``spp`` cosine-weighted paths per vertex."""
    mi = mitsuba()
    import drjit as dr

    V = len(points)
    integrator = mi.load_dict({"type": "path", "max_depth": bounces + 1, "rr_depth": 1000})
    t1, t2 = _frame(normals)
    est = []
    for p in range(passes):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed * 1000 + p, V * spp)
        d = mi.warp.square_to_cosine_hemisphere(sampler.next_2d())
        dx, dy, dz = (np.asarray(c) for c in (d.x, d.y, d.z))
        rep = np.repeat(np.arange(V), spp)
        w = dx[:, None] * t1[rep] + dy[:, None] * t2[rep] + dz[:, None] * normals[rep]
        o = points[rep]
        ray = mi.Ray3f(mi.Point3f(*(o.T.astype(np.float32))),
                       mi.Vector3f(*(w.T.astype(np.float32))))
        L, _, _ = integrator.sample(mscene, sampler, ray)
        si = mscene.ray_intersect(ray)
        Le = si.emitter(mscene).eval(si)
        Le = dr.select(si.is_valid(), Le, 0.0)
        rad = np.stack([np.asarray(L[c]) - np.asarray(Le[c]) for c in range(3)], axis=1)
        est.append(np.pi * rad.reshape(V, spp, 3).mean(axis=1))
    est = np.array(est)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(passes)


def reference_points(gi, pull: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Points and normals at which to trace for a GIResult's rows: each vertex moved
    ``pull`` of the way to its hemicube's eye (off the edges and the surface, far closer
    than the hemicube's own offset).  ``gi`` must be solved on the scene's own triangles
    (``elements=None, emitter_split=None``: its patches' corners are its rows)."""
    from softocc.radiosity import hemicube_eyes

    eyes, _ = hemicube_eyes(gi.positions, gi.normals, gi.patches)
    return gi.positions + pull * (eyes - gi.positions), gi.normals


def lambert_check(n_rays: int = 1 << 20) -> tuple[float, float]:
    """An unoccluded unit-square light 1 above a point facing it, tilted: (Mitsuba's pi x
    mean emitted radiance along cosine rays, Lambert's exact irradiance)."""
    from softocc.lighting import polygon_irradiance
    from softocc.scene.model import Light, Material, Object, Scene
    from softocc.scene.primitives import build

    g = build("quad", size=[1.0, 1.0], center=[0.3, 0.0, 1.0], normal=[0.0, 0.0, -1.0])
    light = Light("l", g.positions, g.triangles, intensity=2.0, color=(1.0, 0.5, 0.25))
    floor = build("plane", size=[0.1, 0.1], center=[0, 0, -5.0], normal=[0, 0, 1.0])
    scn = Scene((Object("far", floor.positions, floor.triangles, material=Material()),),
                (light,), None)
    mi = mitsuba()
    ms = mitsuba_scene(scn)
    p = np.zeros((1, 3))
    n = np.array([[0.0, 0.6, 0.8]])
    t1, t2 = _frame(n)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(7, n_rays)
    d = mi.warp.square_to_cosine_hemisphere(sampler.next_2d())
    w = (np.asarray(d.x)[:, None] * t1 + np.asarray(d.y)[:, None] * t2
         + np.asarray(d.z)[:, None] * n)
    ray = mi.Ray3f(mi.Point3f(0, 0, 0), mi.Vector3f(*(w.T.astype(np.float32))))
    si = ms.ray_intersect(ray)
    Le = si.emitter(ms).eval(si)
    got = np.pi * np.asarray(Le[0]).mean()  # the red channel: radiance 2 x 1
    want = polygon_irradiance(p, n, light.positions, light.triangles, radiance=2.0)[0]
    return float(got), float(want)


def main() -> int:
    import argparse
    import time

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import softocc
    from softocc.radiosity import global_illumination

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene", nargs="?", default=str(Path(__file__).resolve().parents[1]
                                                    / "scenes" / "cornell.toml"))
    ap.add_argument("--bounces", type=int, default=3)
    ap.add_argument("--spp", type=int, default=2048, help="paths per vertex and pass")
    ap.add_argument("--passes", type=int, default=4)
    ap.add_argument("--out", help="save the reference (.npz: positions, normals, direct, "
                                  "indirect, stderr)")
    args = ap.parse_args()
    got, want = lambert_check()
    print(f"unoccluded light: Mitsuba {got:.5f}, Lambert {want:.5f} ({got / want - 1:+.2e})")
    scn = softocc.load_scene(args.scene)
    # The points: the vertices pulled towards their hemicube eyes on the scene's own
    # triangles (the solve's sub-patches do not move them).
    gi = global_illumination(scn, 32, args.bounces, elements=None, emitter_split=None)
    pts, nrm = reference_points(gi)
    ms = mitsuba_scene(scn)
    t = time.perf_counter()
    e_d = direct(ms, scn, pts, nrm)
    e_i, se = indirect(ms, pts, nrm, args.bounces, spp=args.spp, passes=args.passes)
    print(f"reference: {len(pts)} vertices, {args.spp * args.passes} paths each, "
          f"{time.perf_counter() - t:.1f} s")
    ref = e_d + e_i
    if args.out:
        np.savez_compressed(args.out, positions=gi.positions, normals=gi.normals,
                            direct=e_d, indirect=e_i, stderr=se, bounces=args.bounces)
    print("direct nMAE", np.abs(gi.direct - e_d).mean() / np.abs(e_d).mean())
    print("reference noise (mean standard error / mean)", se.mean() / np.abs(ref).mean())
    print("total nMAE, the scene's own patches", np.abs(gi.total - ref).mean()
          / np.abs(ref).mean())
    gi = global_illumination(scn, 32, args.bounces)
    print("total nMAE, hidden elements and sub-patches (the default)",
          np.abs(gi.total - ref).mean() / np.abs(ref).mean())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
