"""The ``softocc`` command: ``render`` a scene, ``inspect`` it, or run the ``demo``.

Exit codes: 0 ok, 2 bad input (the message names the file and what is wrong; no traceback).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def _resolution(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="softocc", description="GL-exact software occlusion "
                                 "queries: per-vertex area-light visibility of scenes.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="sample a scene's per-vertex lighting and shade it")
    r.add_argument("scene", help="a .toml scene, or a model file (.3ds, .obj, .ply, .glb...)")
    r.add_argument("-o", "--output", default=None, help="shaded PNG (perspective mode)")
    r.add_argument("--method", choices=("hq", "lq", "lq5"), default="hq")
    r.add_argument("--resolution", type=_resolution, default=32,
                   help="query viewport side R, or 'auto' (per query, from --tolerance)")
    r.add_argument("--estimator", choices=("ratio", "weighted", "weighted_ratio"),
                   default="ratio", help="how counts become irradiance (see softocc.sample)")
    r.add_argument("--tolerance", type=float, default=1e-3,
                   help="target mean relative irradiance error of --resolution auto")
    r.add_argument("--backend", choices=("soft", "moderngl"), default="soft")
    r.add_argument("--mode", choices=("perspective", "global"), default=None)
    r.add_argument("--exposure", type=float, default=1.0, help="Reinhard exposure")
    r.add_argument("--bounces", type=_bounces, default=0,
                   help="diffuse interreflection bounces (radiosity, hemicubes) to add, or "
                        "'auto': until the total irradiance changes by less than 1e-3")
    r.add_argument("--light-pattern", default=None,
                   help="regex: objects of a model file whose names match are lights")
    r.add_argument("--vertex-data", default=None, help="write the per-vertex results (.npz)")
    r.add_argument("--mesh-out", default=None, help="write the lit mesh (.ply or .glb)")
    r.add_argument("--debug-vertex", nargs=2, metavar=("INDEX", "PNG"), default=None,
                   help="render vertex INDEX's query frustum (light blue, occluders green)")
    r.add_argument("--debug-views", default=None, metavar="DIR",
                   help="write the lit/unlit map and the culling-stage view to DIR")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    i = sub.add_parser("inspect", help="list a scene's objects, lights and bounds")
    i.add_argument("scene")
    i.add_argument("--light-pattern", default=None)
    d = sub.add_parser("demo", help="draw an occluder, print a query count, write a PNG")
    d.add_argument("-o", "--output", default="demo.png", help="PNG to write")
    d.add_argument("--size", type=int, default=256, help="framebuffer side in pixels")
    c = sub.add_parser("cache", help="show where the compiled kernels are cached")
    c.add_argument("--clear", action="store_true",
                   help="delete every cached kernel version (they compile again on next use)")
    return ap


def _cache(args: argparse.Namespace) -> None:
    from . import kernel_cache as kc

    versions = sorted(d for d in kc.INFO.root.glob("kernels-*") if (d / kc.STAMP).is_file())
    size = sum(f.stat().st_size for d in versions for f in d.rglob("*") if f.is_file())
    print(f"kernel cache: {kc.INFO.root} ({len(versions)} versions, {size / 2**20:.1f} MiB); "
          f"this version: {kc.INFO.directory.name}")
    if args.clear:
        gone = kc.purge(kc.INFO.root, keep=0)
        print(f"deleted {len(gone)} versions")


def _first_run_note() -> None:
    """Say so when this version's kernels are not cached yet: the first call compiles."""
    from . import kernel_cache as kc

    if kc.INFO.entries == 0:
        print(f"softocc: first run of this version: compiling the kernels (about 1 minute on "
              f"2 cores; cached in {kc.INFO.directory} for later runs)", file=sys.stderr)


def _load(path: str, light_pattern: str | None):  # noqa: ANN202 - Scene
    from .scene import load

    if not Path(path).is_file():
        raise ValueError(f"{path}: no such scene file")
    return load(path, light_pattern=light_pattern)


def _inspect(args: argparse.Namespace) -> None:
    scene = _load(args.scene, args.light_pattern)
    b = scene.bounds
    print(f"{args.scene}: {len(scene.objects)} objects, {len(scene.lights)} lights, "
          f"mode {scene.mode}, bounds {np.round(b[0], 4).tolist()} .. {np.round(b[1], 4).tolist()}")
    for o in scene.objects:
        print(f"  object {o.name!r}: {len(o.positions)} vertices, {len(o.triangles)} triangles, "
              f"bounds {np.round(o.bounds[0], 4).tolist()} .. {np.round(o.bounds[1], 4).tolist()}")
    for lt in scene.lights:
        extra = "" if lt.normal is None else f", normal {np.round(lt.normal, 4).tolist()}"
        print(f"  light {lt.name!r}: {lt.kind}{' two-sided' if lt.two_sided else ''}, angle "
              f"{lt.angle:g}, intensity {lt.intensity:g}, area {lt.area:.4g}, centre "
              f"{np.round(lt.center, 4).tolist()}{extra}")
    if scene.camera is not None:
        c = scene.camera
        print(f"  camera: eye {np.asarray(c.eye).tolist()}, target {np.asarray(c.target).tolist()}"
              f", fov_y {c.fov_y:g}, size {list(c.size)}")


def _render(args: argparse.Namespace) -> None:
    from skimage.io import imsave

    from . import shade
    from .sampling import sample

    if args.resolution != "auto" and not 1 <= args.resolution <= 4096:
        raise ValueError(f"--resolution must lie in [1, 4096] or be 'auto', got "
                         f"{args.resolution}")
    if not 0 < args.tolerance < 1:
        raise ValueError(f"--tolerance must lie in (0, 1), got {args.tolerance}")
    scene = _load(args.scene, args.light_pattern)
    t = time.perf_counter()
    result = sample(scene, method=args.method, resolution=args.resolution,
                    backend=args.backend, mode=args.mode, progress=not args.quiet,
                    estimator=args.estimator, tolerance=args.tolerance)
    print(f"{args.scene}: {result.mode} mode, method {args.method}, R = {args.resolution}, "
          f"estimator {args.estimator}, backend {args.backend}, "
          f"{time.perf_counter() - t:.2f} s")
    for stage, s in result.stats.items():
        items = ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                          for k, v in s.items())
        print(f"  stage {stage}: {items}")
    seen = result.unoccluded > 0
    if seen.any():
        vis = result.visibility[seen]
        print(f"  {int(result.sampled.sum())} vertices sampled, {int(seen.sum())} vertex-light "
              f"pairs saw their light: mean visibility {vis.mean():.4f}, fully shadowed "
              f"{(vis == 0).mean():.1%}")
    if args.bounces:
        from .radiosity import global_illumination

        if args.bounces != "auto" and not 0 < args.bounces <= 64:
            raise ValueError(f"--bounces must lie in [0, 64] or be 'auto', got {args.bounces}")
        t = time.perf_counter()
        hemicube = 32 if args.resolution == "auto" else args.resolution + args.resolution % 2
        # The light transport needs every vertex: its direct pass runs in global mode.
        gi = global_illumination(
            scene, resolution=hemicube, bounces=args.bounces, backend=args.backend,
            result=result if result.mode == "global" else None,
            direct={"method": args.method, "resolution": args.resolution,
                    "estimator": args.estimator, "tolerance": args.tolerance})
        # The shaded outputs use the total irradiance as one combined column.
        result, scene = gi.sample_result(), gi.scene
        print(f"  radiosity: {gi.bounces} bounces, mean irradiance {gi.direct.mean():.4f} -> "
              f"{gi.total.mean():.4f}, {time.perf_counter() - t:.2f} s")
    if args.vertex_data:
        print(f"  vertex data: {result.save_npz(args.vertex_data)}")
    if args.mesh_out:
        shade.lit_mesh(scene, result, args.mesh_out, args.exposure)
        print(f"  lit mesh: {args.mesh_out}")
    cam_needed = args.output or args.debug_views
    if cam_needed and (scene.camera is None):
        raise ValueError(f"{args.scene}: rendering an image needs a [camera] in the scene")
    if args.output:
        imsave(args.output, shade.render(scene, result, args.backend, args.exposure),
               check_contrast=False)
        print(f"  image: {args.output}")
    if args.debug_views:
        out = Path(args.debug_views)
        out.mkdir(parents=True, exist_ok=True)
        imsave(out / "lit_map.png", shade.lit_map(scene, result, args.backend),
               check_contrast=False)
        imsave(out / "culling.png", shade.culling_view(scene, result, args.backend),
               check_contrast=False)
        print(f"  debug views: {out / 'lit_map.png'}, {out / 'culling.png'}")
    if args.debug_vertex:
        index, png = args.debug_vertex
        try:
            index = int(index)
        except ValueError:
            raise ValueError(f"--debug-vertex INDEX must be an integer, got {index!r}") from None
        imsave(png, shade.debug_vertex(scene, result, index, backend=args.backend),
               check_contrast=False)
        print(f"  sampling of vertex {index}: {png}")


def _bounces(text: str) -> int | str:
    """--bounces: an integer or 'auto'."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") \
            from None


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    try:
        if args.cmd in ("demo", "render"):
            _first_run_note()
        if args.cmd == "demo":
            from .demo import run_demo

            if not 8 <= args.size <= 4096:
                raise ValueError(f"--size must lie in [8, 4096], got {args.size}")
            r = run_demo(args.output, args.size)
            print(f"samples passed: {r['passed']} of {r['unoccluded']} unoccluded light "
                  f"fragments (visibility {r['visibility']:.4f}); passing fragments written "
                  f"to {r['png']}")
        elif args.cmd == "inspect":
            _inspect(args)
        elif args.cmd == "cache":
            _cache(args)
        else:
            _render(args)
    except (ValueError, OSError) as e:  # SceneError is a ValueError
        print(f"softocc: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
