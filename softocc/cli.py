"""The ``softocc`` command: ``render`` a scene, ``inspect`` it, ``animate`` it, or run the
``demo``.

Exit codes: 0 ok, 2 bad input (the message names the file and what is wrong; no traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: no import at run time
    from .result import SampleResult
    from .scene import Scene


def _int_or_auto(text: str) -> int | str:
    """--resolution, --bounces: an integer or 'auto'."""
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
    r.add_argument("--resolution", type=_int_or_auto, default=32,
                   help="query viewport side R, or 'auto' (per query, from --tolerance)")
    r.add_argument("--estimator", choices=("ratio", "weighted", "weighted_ratio"),
                   default="ratio", help="how counts become irradiance (see softocc.sample)")
    r.add_argument("--tolerance", type=float, default=1e-3,
                   help="target mean relative irradiance error of --resolution auto")
    r.add_argument("--backend", choices=("soft", "moderngl"), default="soft")
    r.add_argument("--mode", choices=("perspective", "global"), default=None)
    r.add_argument("--exposure", type=float, default=1.0, help="Reinhard exposure")
    r.add_argument("--bounces", type=_int_or_auto, default=0,
                   help="diffuse interreflection bounces (radiosity, hemicubes) to add, or "
                        "'auto': until the total irradiance changes by less than 1e-3")
    r.add_argument("--refine", type=float, default=None, metavar="TOL",
                   help="split receiver triangles (3 levels, crack-free) where neighbouring "
                        "vertices' direct or total irradiance differ by more than TOL x the "
                        "mean, e.g. 0.05; --mesh-out writes the refined mesh")
    r.add_argument("--vertex-data", default=None, help="write the per-vertex results (.npz)")
    r.add_argument("--mesh-out", default=None, help="write the lit mesh (.ply or .glb)")
    r.add_argument("--debug-vertex", nargs=2, metavar=("INDEX", "PNG"), default=None,
                   help="render vertex INDEX's query frustum (light blue, occluders green)")
    r.add_argument("--debug-views", default=None, metavar="DIR",
                   help="write the lit/unlit map and the culling-stage view to DIR")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="run stages 5-7 on a Dask cluster: its scheduler's tcp://HOST:PORT, "
                        "or 'local' for one on this machine (needs softocc[dask])")
    r.add_argument("--workers", type=int, default=None,
                   help="worker processes of --scheduler local (default: one per core)")
    r.add_argument("--store", default=None, metavar="DIR",
                   help="with --scheduler: write the results chunk by chunk to DIR; a rerun "
                        "skips the chunks already there")
    _model_options(r)
    i = sub.add_parser("inspect", help="list a scene's objects, materials, lights and bounds")
    i.add_argument("scene")
    _model_options(i)
    d = sub.add_parser("demo", help="draw an occluder, print a query count, write a PNG")
    d.add_argument("-o", "--output", default="demo.png", help="PNG to write")
    d.add_argument("--size", type=int, default=256, help="framebuffer side in pixels")
    from .cli_animate import add_parser as add_animate

    add_animate(sub)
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

    if kc.cached_entries() == 0:
        print(f"softocc: first run of this version: compiling the kernels (about 1 minute on "
              f"2 cores; cached in {kc.INFO.directory} for later runs)", file=sys.stderr)


def _model_options(p: argparse.ArgumentParser) -> None:
    """The options of model-file scenes (not TOML scenes: those set them in the file)."""
    p.add_argument("--up", choices=("y", "z"), default=None,
                   help="up axis of a model file's coordinates (default: y for .glb, .gltf, "
                   ".obj, .ply; z for .3ds, .stl and the rest); y-up is rotated to z-up")
    p.add_argument("--light-pattern", default=None,
                   help="regex: objects of a model file whose names match are lights")
    p.add_argument("--light-kind", choices=("area", "spot", "omni"), default=None,
                   help="kind of a model file's lights (default: omni if closed, else area)")
    p.add_argument("--light-angle", type=float, default=None, metavar="DEG",
                   help="full cone of --light-kind spot, degrees (< 180)")
    p.add_argument("--floor", action="store_true", default=None,
                   help="add a floor under a model file's bounds (contact shadows)")


def _load(args: argparse.Namespace) -> Scene:
    """The scene ``args.scene`` with the model-file options; ``render`` prints what the
    loader assumed or added (a default light, camera, floor; the up axis)."""
    from .scene import load

    path = Path(args.scene)
    if not path.is_file():
        raise ValueError(f"{args.scene}: no such scene file")
    options = {"up": args.up, "light_pattern": args.light_pattern,
               "light_kind": args.light_kind, "light_angle": args.light_angle,
               "floor": args.floor}
    if args.cmd == "render" and path.suffix.lower() != ".toml":
        # An image needs a camera: a model without one is framed; bakes stay global.
        options["default_camera"] = bool(args.output or args.debug_views
                                         or args.mode == "perspective")
    scene = load(path, **options)
    if args.cmd == "render":
        for note in scene.notes:
            print(f"{args.scene}: {note}")
    return scene


def _inspect(args: argparse.Namespace) -> None:
    scene = _load(args)
    b = scene.bounds
    print(f"{args.scene}: {len(scene.objects)} objects, {len(scene.lights)} lights, "
          f"mode {scene.mode}, bounds {np.round(b[0], 4).tolist()} .. {np.round(b[1], 4).tolist()}")
    for note in scene.notes:
        print(f"  note: {note}")
    materials = {}
    for o in scene.objects:
        print(f"  object {o.name!r}: {len(o.positions)} vertices, {len(o.triangles)} triangles, "
              f"material {o.material.name!r}, bounds {np.round(o.bounds[0], 4).tolist()} .. "
              f"{np.round(o.bounds[1], 4).tolist()}")
        materials.setdefault(o.material.name, []).append(o.material)
    for name, ms in materials.items():
        m = ms[0]
        tex = "no" if m.texture is None else f"yes ({m.texture.shape[1]}x{m.texture.shape[0]})"
        emits = f"emission {np.round(m.emission, 4).tolist()}" if m.emissive else "not emissive"
        print(f"  material {name!r}: color {np.round(m.color, 4).tolist()}, texture {tex}, "
              f"{emits}, used by {len(ms)}")
    for lt in scene.lights:
        extra = "" if lt.normal is None else f", normal {np.round(lt.normal, 4).tolist()}"
        print(f"  light {lt.name!r}: {lt.kind}{' two-sided' if lt.two_sided else ''}, angle "
              f"{lt.angle:g}, intensity {lt.intensity:g}, area {lt.area:.4g}, centre "
              f"{np.round(lt.center, 4).tolist()}{extra}")
    if scene.camera is not None:
        c = scene.camera
        print(f"  camera: eye {np.asarray(c.eye).tolist()}, target {np.asarray(c.target).tolist()}"
              f", fov_y {c.fov_y:g}, size {list(c.size)}")
    elif Path(args.scene).suffix.lower() != ".toml":
        print("  camera: none (global mode; render -o frames the model in a three-quarter view)")


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _render(args: argparse.Namespace) -> None:
    _check_arguments(args)
    scene = _load(args)
    mode, why = _mode(args, scene)
    with _warnings_to_stderr():
        t = time.perf_counter()
        result = _sample(args, scene, mode)
        _report(args, result, why, time.perf_counter() - t)
        scene, result = _bounce(args, scene, result)
        _write_outputs(args, scene, result)


def _check_arguments(args: argparse.Namespace) -> None:
    """The errors the arguments alone show, before anything is loaded or sampled."""
    if args.resolution != "auto" and not 1 <= args.resolution <= 4096:
        raise ValueError(f"--resolution must lie in [1, 4096] or be 'auto', got "
                         f"{args.resolution}")
    if not 0 < args.tolerance < 1:
        raise ValueError(f"--tolerance must lie in (0, 1), got {args.tolerance}")
    if args.bounces != "auto" and not 0 <= args.bounces <= 64:
        raise ValueError(f"--bounces must lie in [0, 64] or be 'auto', got {args.bounces}")
    if args.refine is not None and not 0 < args.refine < float("inf"):
        raise ValueError(f"--refine must be a positive number, got {args.refine}")
    if not 0 < args.exposure < float("inf"):
        raise ValueError(f"--exposure must be a positive number, got {args.exposure}")
    _check_scheduler(args)
    if args.debug_vertex:
        try:
            int(args.debug_vertex[0])
        except ValueError:
            raise ValueError(f"--debug-vertex INDEX must be an integer, got "
                             f"{args.debug_vertex[0]!r}") from None
    from .meshio import MESH_SUFFIXES

    files = [("-o", args.output, IMAGE_SUFFIXES), ("--mesh-out", args.mesh_out, MESH_SUFFIXES),
             ("--vertex-data", args.vertex_data, (".npz",)),
             ("--debug-vertex", args.debug_vertex and args.debug_vertex[1], IMAGE_SUFFIXES)]
    for option, name, suffixes in files:
        if name:
            path = Path(name)
            if path.suffix.lower() not in suffixes:
                raise ValueError(f"{option} {name}: expected a file ending in "
                                 f"{' or '.join(suffixes)}")
            if path.is_dir():
                raise ValueError(f"{option} {name}: is a directory")
            _check_writable(option, path, path.parent)
    if args.debug_views:
        out = Path(args.debug_views)
        # The nearest folder that exists (it may be DIR itself): mkdir makes the rest.
        _check_writable("--debug-views", out, next(d for d in (out, *out.parents)
                                                   if d.exists()))


def _check_scheduler(args: argparse.Namespace) -> None:
    """--scheduler, --workers and --store: a well-formed address that answers, before
    anything is sampled."""
    if args.scheduler is None:
        if args.workers is not None or args.store is not None:
            raise ValueError("--workers and --store need --scheduler")
        return
    from . import distributed

    args.scheduler = distributed.parse_address(args.scheduler)
    if args.workers is not None and (args.scheduler != "local" or args.workers < 1):
        raise ValueError("--workers needs --scheduler local and a count of at least 1, got "
                         f"{args.workers}")
    distributed.check(args.scheduler)


def _check_writable(option: str, path: Path, folder: Path) -> None:
    """ValueError unless ``folder``, where ``path`` goes, is a directory we may write."""
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{option} {path}: {folder} is not a directory")
    if not folder.is_dir():
        raise ValueError(f"{option} {path}: no such directory {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: directory {folder} is not writable")


def _mode(args: argparse.Namespace, scene: Scene) -> tuple[str, str]:
    """The sampling mode and why it is the one: --mode, else global when a bake output
    (--mesh-out, --vertex-data) is asked (a bake covers every vertex, and an image
    rendered from it is as good), else the scene's.  Refuses images without a camera."""
    if (args.output or args.debug_views) and scene.camera is None:
        raise ValueError(f"{args.scene}: rendering an image (-o, --debug-views) needs a "
                         "[camera] in the scene")
    if args.mode:
        return args.mode, ("the vertices the camera sees" if args.mode == "perspective"
                           else "every vertex")
    if args.mesh_out or args.vertex_data:
        return "global", "every vertex: the default for --mesh-out / --vertex-data"
    if scene.mode == "perspective":
        return "perspective", "the vertices the camera sees"
    return "global", "every vertex: the scene has no camera"


def _sample(args: argparse.Namespace, scene: Scene, mode: str) -> SampleResult:
    from .sampling import sample

    settings = dict(method=args.method, resolution=args.resolution, backend=args.backend,
                    mode=mode, progress=not args.quiet, estimator=args.estimator,
                    tolerance=args.tolerance, store=args.store)
    if args.scheduler != "local":
        return sample(scene, client=args.scheduler, **settings)
    from .distributed import local_cluster

    with local_cluster(args.workers) as client:
        return sample(scene, client=client, **settings)


def _report(args: argparse.Namespace, result: SampleResult, why: str,
            seconds: float) -> None:
    """The summary: settings, each stage's statistics, what the vertex-light pairs saw."""
    print(f"{args.scene}: {result.mode} mode ({why}), method {args.method}, "
          f"R = {args.resolution}, estimator {args.estimator}, backend {args.backend}, "
          f"{seconds:.2f} s")
    for stage, s in result.stats.items():
        items = [f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                 for k, v in s.items()
                 if k not in ("seconds", "compile seconds", "distributed")]
        compiling = s.get("compile seconds", 0.0)
        items.append(f"seconds {s['seconds']:.3f}"
                     + (f" ({compiling:.1f} compiling kernels)" if compiling >= 0.05 else ""))
        print(f"  stage {stage}: {', '.join(items)}")
    # Pairs decided without drawing (no occluder in the frustum) saw the whole light.
    known = result.known
    queried = (result.pair_resolution > 0) | known
    seen = (result.unoccluded > 0) | known
    line = (f"  {int(result.sampled.sum())} vertices sampled; {int(seen.sum())} of "
            f"{int(queried.sum())} queried vertex-light pairs saw their light "
            f"({int(known.sum())} decided without drawing)")
    if seen.any():
        vis = result.visibility[seen]
        line += f": mean visibility {vis.mean():.4f}, fully shadowed {(vis == 0).mean():.1%}"
    print(line)


def _bounce(args: argparse.Namespace, scene: Scene,
            result: SampleResult) -> tuple[Scene, SampleResult]:
    """(scene, result) with --bounces of diffuse interreflection added: the total
    irradiance as one combined column, over the GI's scene (its receivers, refined where
    asked).  The light transport needs every vertex: its direct pass runs in global mode."""
    if not args.bounces and args.refine is None:
        return scene, result
    from .gi_meshes import uses_solve_meshes
    from .radiosity import global_illumination

    t = time.perf_counter()
    hemicube = 32 if args.resolution == "auto" else args.resolution + args.resolution % 2
    # The direct pass is reused where it covers every vertex and the solve needs no
    # direct pass of its own (sub-patches, hidden elements: small scenes).
    reuse = result.mode == "global" and not uses_solve_meshes(scene)
    gi = global_illumination(
        scene, resolution=hemicube, bounces=args.bounces, backend=args.backend,
        result=result if reuse else None, refine=args.refine,
        direct={"method": args.method, "resolution": args.resolution,
                "estimator": args.estimator, "tolerance": args.tolerance})
    refined = gi.stats.get("refine vertices")
    print(f"  radiosity: {gi.bounces} bounces, mean irradiance {gi.direct.mean():.4f} -> "
          f"{gi.total.mean():.4f}, {time.perf_counter() - t:.2f} s"
          + (f"; refined {' -> '.join(map(str, refined))} vertices" if refined else ""))
    return gi.scene, gi.sample_result()


def _write_outputs(args: argparse.Namespace, scene: Scene, result: SampleResult) -> None:
    from skimage.io import imsave

    from . import shade

    if args.vertex_data:
        print(f"  vertex data: {result.save_npz(args.vertex_data, scene)}")
    if args.mesh_out:
        print(f"  lit mesh: {shade.lit_mesh(scene, result, args.mesh_out, args.exposure)}")
    if args.output:
        imsave(args.output, shade.render(scene, result, args.backend, args.exposure),
               check_contrast=False)
        print(f"  image: {args.output} (shaded from the {result.mode}-mode result)")
    if args.debug_views:
        out = Path(args.debug_views)
        out.mkdir(parents=True, exist_ok=True)
        imsave(out / "lit_map.png", shade.lit_map(scene, result, args.backend),
               check_contrast=False)
        imsave(out / "culling.png", shade.culling_view(scene, result, args.backend),
               check_contrast=False)
        print(f"  debug views: {out / 'lit_map.png'}, {out / 'culling.png'}")
    if args.debug_vertex:
        index, png = int(args.debug_vertex[0]), args.debug_vertex[1]
        imsave(png, shade.debug_vertex(scene, result, index, backend=args.backend),
               check_contrast=False)
        print(f"  sampling of vertex {index}: {png}")


@contextlib.contextmanager
def _warnings_to_stderr() -> Iterator[None]:
    """Warnings as "softocc: warning: ..." lines on stderr as they come, each text once."""
    shown: set[str] = set()

    def show(message: Warning | str, category: type, filename: str, lineno: int,
             file: object = None, line: str | None = None) -> None:
        if str(message) not in shown:
            shown.add(str(message))
            print(f"softocc: warning: {message}", file=sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.simplefilter("always", UserWarning)
        warnings.showwarning = show
        yield



def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    try:
        if args.cmd in ("demo", "render", "animate"):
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
        elif args.cmd == "animate":
            from .cli_animate import run

            with _warnings_to_stderr():
                run(args)
        else:
            _render(args)
    except (ValueError, OSError) as e:  # SceneError is a ValueError
        print(f"softocc: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
